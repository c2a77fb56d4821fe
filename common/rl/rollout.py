"""The rollout batch: what a worker collects in one rollout and the learner trains on."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass
class Rollout:
    """T steps of B environments, collected with one weights version.

    Shapes (T = frames per env per rollout, B = envs in the worker, L = tokenizer.MAX_TOKENS):
      images      uint8   [T, B, 7, 7, 3]  symbolic egocentric view before each action
      directions  uint8   [T, B]           agent direction before each action (0..3)
      tokens      uint8   [T, B, L]        mission token ids, PAD-padded
      actions     uint8   [T, B]           action taken (0 .. model.n_actions - 1)
      rewards     float32 [T, B]           reward received after the action (with [env]'s shaping, common.env.bonus)
      dones       bool    [T, B]           the episode ended after this action (terminated or truncated)
      logp        float32 [T, B]           log pi_behaviour(action | obs), for V-trace and PPO's ratios
      last_images uint8   [B, 7, 7, 3]     observation after the last step, to bootstrap V
      last_directions uint8 [B]
      last_tokens uint8   [B, L]
      memory      float32 [C, B, K] or None  the model's recurrent state before steps 0, S, 2S, ...
                                       (C = T / S chunks of the learner's memory stride S, K = 2 x
                                       memory_size with use_memory; None without)
    """

    PER_ENV: ClassVar[tuple[str, ...]] = ("last_images", "last_directions", "last_tokens")
    """The fields that are [B, ...] (the others are [T, B, ...])."""

    images: np.ndarray
    directions: np.ndarray
    tokens: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    logp: np.ndarray
    last_images: np.ndarray
    last_directions: np.ndarray
    last_tokens: np.ndarray
    memory: np.ndarray | None = None

    @property
    def num_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def num_envs(self) -> int:
        return int(self.actions.shape[1])

    @property
    def frames(self) -> int:
        return self.num_steps * self.num_envs


# Training and evaluation layouts never overlap: reset seeds are drawn from disjoint ranges.
TRAIN_SEEDS = (0, 2**31)
EVAL_SEEDS = (2**31, 2**32)


@dataclass(frozen=True)
class EpisodeEnd:
    """One finished episode of an env slot."""

    env: int
    subtask: str
    ret: float
    success: bool
    length: int
    seed: int
    outcome: str


class EnvSlots:
    """B environments stepped in-process, each with its own subtask and seed stream.

    `make_env(subtask)` makes a slot's environment (default: the household's, through
    `common.env.factory.make_env` with the default [env] table).

    A slot's subtask may be changed at any time; it takes effect at that slot's next reset, so
    an episode is never cut short by a new assignment (one that has not taken a step yet switches
    at once).
    """

    def __init__(self, n: int, subtask: str, seed: int, *, seeds: tuple[int, int] = TRAIN_SEEDS, make_env=None):
        if make_env is None:
            from functools import partial

            from common.env.factory import EnvConfig
            from common.env.factory import make_env as make

            make_env = partial(make, EnvConfig())
        self._make_env = make_env
        self._rngs = [np.random.default_rng([seed, i]) for i in range(n)]
        self._seeds = seeds
        self.next_subtask = [subtask] * n
        self.subtask = [subtask] * n
        self.envs = [self._make_env(subtask) for _ in range(n)]
        self.seed = [0] * n
        self.ret = np.zeros(n, np.float32)
        self.length = np.zeros(n, np.int64)
        # The current observations, kept as arrays: each step writes a slot's image and
        # direction in place; its mission tokens change only at a reset.
        first = [self._reset(i) for i in range(n)]
        self._images = np.stack([o["image"] for o in first])
        self._directions = np.array([o["direction"] for o in first], np.uint8)
        self._tokens = np.stack([self._encode(o["mission"]) for o in first])

    def __len__(self) -> int:
        return len(self.envs)

    def assign(self, env: int, subtask: str) -> None:
        """Run `subtask` from the next reset of slot `env` (-1: every slot). A slot whose episode
        has not taken a step switches now, on the seed it drew: a worker's first episodes, reset
        before the teacher's first assignment came, run the curriculum's subtask, not the default."""
        for i in range(len(self)) if env < 0 else [env]:
            self.next_subtask[i] = subtask
            if self.length[i] == 0 and subtask != self.subtask[i]:
                self._set_observation(i, self._reset(i, new_seed=False))

    def _reset(self, i: int, new_seed: bool = True) -> dict:
        if self.next_subtask[i] != self.subtask[i]:
            self.envs[i].close()
            self.envs[i] = self._make_env(self.next_subtask[i])
            self.subtask[i] = self.next_subtask[i]
        if new_seed:
            self.seed[i] = int(self._rngs[i].integers(*self._seeds))
        obs, _ = self.envs[i].reset(seed=self.seed[i])
        self.ret[i] = 0.0
        self.length[i] = 0
        return obs

    def _set_observation(self, i: int, obs: dict) -> None:
        self._images[i] = obs["image"]
        self._directions[i] = obs["direction"]
        self._tokens[i] = self._encode(obs["mission"])

    @staticmethod
    def _encode(mission: str) -> np.ndarray:
        from common.env import tokenizer

        return tokenizer.encode(mission)

    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(images uint8 [B,7,7,3], directions uint8 [B], tokens uint8 [B,L]) of the current observations (copies)."""
        return self._images.copy(), self._directions.copy(), self._tokens.copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[EpisodeEnd]]:
        """Step every slot; finished slots are reset. Returns rewards [B] (with the env's exploration bonus,
        if any), dones [B] and the episodes that ended (their returns without it)."""
        rewards = np.zeros(len(self), np.float32)
        dones = np.zeros(len(self), bool)
        ended = []
        for i, env in enumerate(self.envs):
            obs, reward, terminated, truncated, info = env.step(int(actions[i]))
            rewards[i] = reward + info.get("bonus", 0.0)  # [env]'s shaping, for the learner alone
            self.ret[i] += reward
            self.length[i] += 1
            if terminated or truncated:
                dones[i] = True
                ended.append(EpisodeEnd(i, self.subtask[i], float(self.ret[i]), bool(info.get("success", False)),
                                        int(self.length[i]), self.seed[i], str(info.get("outcome", "timeout"))))
                self._set_observation(i, self._reset(i))
            else:
                self._images[i] = obs["image"]
                self._directions[i] = obs["direction"]
        return rewards, dones, ended


def collect(slots: EnvSlots, policy, num_steps: int, memory: np.ndarray | None = None, memory_stride: int | None = None,
            ) -> tuple[Rollout, list[EpisodeEnd], np.ndarray | None]:
    """Run `num_steps` steps in every slot -> (rollout, episodes ended, memory after it).

    `policy(images, directions, tokens, memory) -> (actions, logp, memory)` (numpy; memory None
    for a memoryless model). The memory of a slot whose episode ended restarts from zero, as the
    learner's replay of the rollout does (`common.rl.recurrence`); pass the returned memory back in.
    The rollout keeps the memory before every `memory_stride`-th step (default `num_steps`: the
    first step's only), the start of each of the learner's chunks.
    """
    images, directions, tokens = slots.observe()
    T, B = num_steps, len(slots)
    stride = memory_stride or T
    if T % stride:
        raise ValueError(f"memory stride {stride} does not divide the rollout's {T} steps")
    starts = []
    r = Rollout(images=np.empty((T, *images.shape), np.uint8), directions=np.empty((T, B), np.uint8),
                tokens=np.empty((T, *tokens.shape), np.uint8), actions=np.empty((T, B), np.uint8),
                rewards=np.empty((T, B), np.float32), dones=np.empty((T, B), bool), logp=np.empty((T, B), np.float32),
                last_images=images, last_directions=directions, last_tokens=tokens)
    ended: list[EpisodeEnd] = []
    for t in range(T):
        if memory is not None and t % stride == 0:
            starts.append(memory.copy())
        r.images[t], r.directions[t], r.tokens[t] = r.last_images, r.last_directions, r.last_tokens
        r.actions[t], r.logp[t], memory = policy(r.images[t], r.directions[t], r.tokens[t], memory)
        r.rewards[t], r.dones[t], finished = slots.step(r.actions[t])
        if memory is not None:
            memory[r.dones[t]] = 0.0
        ended += finished
        r.last_images, r.last_directions, r.last_tokens = slots.observe()
    r.memory = np.stack(starts) if starts else None  # C x B x K
    return r, ended, memory
