"""The manual curricula (paper 3.2): a trajectory of subtasks with a pacing and an ordering."""

from __future__ import annotations

import collections
import itertools
from collections.abc import Sequence

import numpy as np

from common.curricula.base import Teacher
from common.curricula.checks import check

RANDOM_ORDERS_SEED = 20261218
"""Seed of the one shuffle that lists the random orderings; a run's seed indexes the list."""


def random_order(n: int, seed: int) -> tuple[int, ...]:
    """The random ordering of a trajectory of `n` subtasks for run seed `seed`, as indices.

    Every permutation of range(n) except the regular (identity) and anti (reversed) ones,
    shuffled once with RANDOM_ORDERS_SEED; seed k takes the k-th (modulo their number), so
    seeds 0..n!-3 each get an order of their own, none of them regular or anti. (A permutation
    drawn from each seed's own generator repeats: seeds 0 and 2 drew the same order of five.)
    """
    if not 3 <= n <= 8:
        raise ValueError(f"ordering: random needs a trajectory of 3 to 8 subtasks, got {n}")
    identity, reverse = tuple(range(n)), tuple(range(n - 1, -1, -1))
    orders = [p for p in itertools.permutations(range(n)) if p not in (identity, reverse)]
    shuffled = np.random.default_rng(RANDOM_ORDERS_SEED).permutation(len(orders))
    return orders[int(shuffled[seed % len(orders)])]


class ManualCurriculum(Teacher):
    """Paper 3.2: a trajectory's subtasks in a fixed order, `pacing` learner frames each, then the target.
    With `advance_at`, a subtask ends early once its recent training success reaches it."""

    @classmethod
    def create(cls, cfg, *, subtasks, target, trajectories, arms):
        traj = tuple(trajectories[cfg.trajectory])
        check(set(traj) <= set(subtasks), "trajectory", f"a trajectory over {', '.join(subtasks)}", traj)
        if cfg.ordering == "regular":
            order = traj
        elif cfg.ordering == "anti":
            order = traj[::-1]
        else:
            order = tuple(traj[i] for i in random_order(len(traj), cfg.seed))
        return cls(cfg, subtasks=subtasks, target=target, order=order)

    def __init__(self, cfg, *, subtasks, target, order: Sequence[str]):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=order)
        self.order = tuple(order)
        # With advance_at: the subtask being trained, the frames it started at, and its recent successes.
        self._stage, self._stage_start = 0, 0
        self._recent: collections.deque[bool] = collections.deque(maxlen=cfg.advance_window)

    def update(self, result):
        reward = super().update(result)
        if self.cfg.advance_at is not None and self._stage < len(self.order) and result.subtask == self.order[self._stage]:
            self._recent.append(bool(result.success))
        return reward

    def _choose(self, frames):
        if self.cfg.advance_at is None:
            k = frames // self.cfg.pacing
        else:
            self._advance(frames)
            k = self._stage
        subtask = self.order[k] if k < len(self.order) else self.target
        return subtask, {}, self._one_hot(subtask)

    def _advance(self, frames: int) -> None:
        """Move on while the current subtask is mastered (its last advance_window episodes) or has had its pacing."""
        while self._stage < len(self.order):
            if frames - self._stage_start >= self.cfg.pacing:
                self._stage_start += self.cfg.pacing  # a stage that ran out of frames ends where its budget did
            elif len(self._recent) == self._recent.maxlen and sum(self._recent) >= self.cfg.advance_at * len(self._recent):
                self._stage_start = frames
            else:
                return
            self._stage += 1
            self._recent.clear()

    def _state(self):
        if self.cfg.advance_at is None:
            return {"order": list(self.order)}
        return {"order": list(self.order), "stage": self._stage, "stage_start": self._stage_start,
                "recent": [int(s) for s in self._recent]}

    def _load(self, d):
        # The saved order wins: a random ordering survives a restart with another seed.
        self.order = self.arms = tuple(d["order"])
        if self.cfg.advance_at is not None:
            self._stage, self._stage_start = int(d.get("stage", 0)), int(d.get("stage_start", 0))
            self._recent.clear()
            self._recent.extend(bool(s) for s in d.get("recent", ()))
