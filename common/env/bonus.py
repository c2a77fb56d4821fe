"""Shaping of the learner's rewards (`[env] count_bonus`, `wrong_end_penalty`, `room_bonus`), never of returns.

Each wrapper adds its term to a step's ``info["bonus"]``; the rollout's rewards add the bonus
(`common.rl.rollout.EnvSlots`), while episode returns, successes, the teacher's inputs and
evaluations stay the environment's.

- CountBonus: ``count_bonus / sqrt(n)``, n the visits of the agent's cell in this episode, the start
  cell counted at reset (Strehl and Littman 2008's 1/sqrt(n) rule, counted per episode as in
  episodic-count methods).
- WrongEndPenalty: ``-wrong_end_penalty`` on the step that ends an episode on a wrong object or
  appliance (another environment's failure: an end before the step limit without success). The
  household gives such an end the reward of a timeout, 0, so without it a wrong pickup teaches the
  agent nothing about the words that it did not follow.
- RoomBonus: ``room_bonus`` on the step on which the agent first enters a room of its episode, the
  start room counted at reset: at most rooms - 1 bonuses an episode, so it cannot be farmed. The
  count bonus rewards new cells of the room the agent is in as much as a door's; this one rewards
  only going through doors, which is what the students fail to do where the target starts in
  another room (docs/results.md, "The student search").
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Callable

import gymnasium

WRONG_ENDS = ("wrong_object", "wrong_appliance", "failure")
"""The outcomes (info["outcome"], common.rl.outcomes) that WrongEndPenalty charges."""


def _with_bonus(info: dict, term: float) -> dict:
    return {**info, "bonus": info.get("bonus", 0.0) + term}


class CountBonus(gymnasium.Wrapper):
    """`info["bonus"]` on every step of a minigrid environment (one with `agent_pos`)."""

    def __init__(self, env: gymnasium.Env, coef: float):
        super().__init__(env)
        self.coef = coef
        self._visits: Counter = Counter()

    def _cell(self) -> tuple[int, int]:
        x, y = self.env.unwrapped.agent_pos
        return int(x), int(y)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._visits = Counter([self._cell()])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        cell = self._cell()
        self._visits[cell] += 1
        return obs, reward, terminated, truncated, _with_bonus(info, self.coef / math.sqrt(self._visits[cell]))


class WrongEndPenalty(gymnasium.Wrapper):
    """`info["bonus"]` of -penalty on the step that ends an episode in one of WRONG_ENDS (an environment
    whose info names its outcome: the household's, or any made by common.env.factory)."""

    def __init__(self, env: gymnasium.Env, penalty: float):
        super().__init__(env)
        self.penalty = penalty

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated and info.get("outcome") in WRONG_ENDS:
            info = _with_bonus(info, -self.penalty)
        return obs, reward, terminated, truncated, info


def room_of(env: Any) -> Callable[[int, int], Any] | None:
    """The room of a cell as a hashable key (None for a cell in no room, as the household's doors),
    for an unwrapped environment with rooms: the household's (each with `contains`) or a minigrid
    RoomGrid's (`room_from_pos`); None for an environment without rooms."""
    rooms = getattr(env, "rooms", None)
    if isinstance(rooms, list) and rooms and all(hasattr(r, "contains") for r in rooms):
        return lambda i, j: next((k for k, r in enumerate(env.rooms) if r.contains(i, j)), None)
    if hasattr(env, "room_from_pos") and getattr(env, "room_grid", None):
        return lambda i, j: tuple(env.room_from_pos(i, j).top)
    return None


class RoomBonus(gymnasium.Wrapper):
    """`info["bonus"]` of room_bonus on the step into a room not yet entered in the episode (an
    environment with rooms: see room_of)."""

    def __init__(self, env: gymnasium.Env, coef: float):
        super().__init__(env)
        self.coef = coef
        self._entered: set = set()
        self._where: Callable[[int, int], Any] | None = None

    def _room(self) -> Any:
        x, y = self.env.unwrapped.agent_pos
        return self._where(int(x), int(y))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._where = room_of(self.env.unwrapped)
        if self._where is None:
            name = self.env.spec.id if self.env.spec else type(self.env.unwrapped).__name__
            raise ValueError(f"env: {name} has no rooms (the household's, or a minigrid RoomGrid's) to tell "
                             "entries by: env.room_bonus needs them (set it to 0)")
        self._entered = {self._room()}
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        room = self._room()
        if room is not None and room not in self._entered:
            self._entered.add(room)
            info = _with_bonus(info, self.coef)
        return obs, reward, terminated, truncated, info
