"""Shaping of the learner's rewards (`[env] count_bonus`, `[env] wrong_end_penalty`), never of returns.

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
"""

from __future__ import annotations

import math
from collections import Counter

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
