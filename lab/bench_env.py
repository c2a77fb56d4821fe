"""Benchmarks behind `tscl bench ...`.

bench env: environment steps per second with random actions, resets included, for the
target mission level on each spatial level, next to minigrid's MiniGrid-MultiRoom-N4-S5-v1
measured in the same process, interleaved run by run so that both see the same machine load.
Every env is made with gymnasium.make (same wrappers for all); the figure is the median of
the runs.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

MULTIROOM_ID = "MiniGrid-MultiRoom-N4-S5-v1"


@dataclass(frozen=True)
class EnvRate:
    """name: what was measured; rates: steps/s of each run; median: their median."""

    name: str
    rates: tuple[float, ...]

    @property
    def median(self) -> float:
        return statistics.median(self.rates)


def env_steps_per_second(env, steps: int, seed: int) -> float:
    """One run: `steps` random actions from reset(seed), resetting whenever an episode ends."""
    actions = np.random.default_rng(seed).integers(0, env.action_space.n, steps).tolist()
    start = time.perf_counter()
    env.reset(seed=seed)
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def bench_env(subtasks: tuple[str, ...] = ("M3S1", "M3S2", "M3S3"), *, steps: int = 20_000,
              runs: int = 5, seed: int = 0, grid=None) -> list[EnvRate]:
    """Median steps/s of each subtask and of MultiRoom-N4-S5 (last in the list)."""
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid-* ids)

    import common

    envs = {s: gym.make(common.ENV_ID, subtask=s, grid=grid) for s in subtasks}
    envs[MULTIROOM_ID] = gym.make(MULTIROOM_ID)
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for env in envs.values():  # warm-up: the env checker's first-call checks, caches
        env_steps_per_second(env, min(steps, 1000), seed)
    for run in range(runs):
        for name, env in envs.items():
            rates[name].append(env_steps_per_second(env, steps, seed + run))
    return [EnvRate(name, tuple(r)) for name, r in rates.items()]
