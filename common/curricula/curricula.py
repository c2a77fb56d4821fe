"""Curricula of the teacher service (paper 3.2-3.3; Matiisen et al., arXiv 1707.00183).

One small interface, `Curriculum`: `update` on every episode result, `next` when a worker asks
what to run. Nothing here knows the transport; `services/teacher` moves results and decisions
between zenoh and these objects. The maths lives in `common.curricula.bandits`.

Time is counted two ways: the teacher step (number of episode results seen, the "t" of the
bandit algorithms and the window regression) and the learner frames passed to `next` (manual
pacing and the teacher-to-target handover), so both hold with any number of workers.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.curricula import bandits

NAMES = ("target", "manual", "online", "window", "sampling", "naive", "uniform")
ORDERINGS = ("regular", "anti", "random")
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


@dataclass(frozen=True)
class EpisodeResult:
    """One finished episode, as reported by a worker."""

    worker: str
    subtask: str
    ret: float
    """Episode return."""
    success: bool
    length: int
    frames: int
    """Learner frames when the episode ended; 0 if unknown."""


@dataclass(frozen=True)
class Decision:
    """The teacher's answer to one worker."""

    subtask: str
    episodes: int
    """How many episodes the worker runs before asking again."""
    reward: float | None
    """Teacher reward of this worker's latest update; None before any or where not applicable."""
    q: dict[str, float]
    """Per-subtask values behind the choice: Q (online, window, naive), sampled rewards
    (sampling; empty buffers absent), empty for schedules (target, manual, uniform)."""
    probs: dict[str, float]
    """Probability of each subtask (all of them) under which the choice was drawn; one-hot for
    deterministic choices and for sampling (its argmax of draws has no closed form)."""


@dataclass(frozen=True, kw_only=True)
class CurriculumConfig:
    """Settings of the teacher's curriculum; validated on construction."""

    name: str = "target"
    """One of NAMES. Default "target": the paper's baseline, the target task from the start."""
    trajectory: str = "A"
    """Manual curriculum's trajectory, a key of the grid's trajectories (A, B, C). Default A (paper fig. 3)."""
    pacing: int = 300_000
    """Manual: learner frames per subtask (> 0). Default 300K, the smallest the paper compares (3.2, fig. 5)."""
    ordering: str = "regular"
    """Manual: "regular" (increasing complexity), "anti" (decreasing) or "random" (seeded). Default regular (paper 3.2)."""
    alpha: float = 0.1
    """Learning rate of Q's moving average, in (0, 1]. Default 0.1 (Matiisen et al.'s code, bandit_lr)."""
    tau: float = 0.0004
    """Boltzmann temperature (> 0). Default 0.0004 (Matiisen et al.'s code; their scores, like our returns, lie in [0, 1])."""
    epsilon: float | None = None
    """None: Boltzmann selection; a float in [0, 1]: epsilon-greedy instead (Matiisen et al. use 0.1). Default None (paper 3.3: Boltzmann)."""
    use_abs: bool = False
    """Select on |Q| (sampling: on |sampled reward|) to revisit forgotten subtasks. Default False (Matiisen et al.'s code)."""
    window: int = 10
    """N: returns kept per subtask (window), rewards kept (sampling), episodes per slope (naive); >= 2. Default 10 (Matiisen et al.)."""
    window_frames: int | None = None
    """Window: instead of the last N returns against teacher steps, the returns of the subtask's episodes that
    ended within this many learner frames of its latest one (and the one before if only one did), against
    those frames (>= 1). Default None. Matiisen et al.'s Minecraft code takes the last 10,000 timesteps."""
    episodes_per_decision: int = 1
    """Episodes a worker runs per decision (>= 1); naive asks for `window` instead (Matiisen alg. 2).
    Default 1: Matiisen et al.'s Minecraft teacher picks a task after every episode."""
    teacher_frames: int | None = None
    """Learner frames after which every decision is the target (>= 0), as in paper fig. 7. Default None: never."""
    subtasks: tuple[str, ...] | None = None
    """Subtasks the automatic and uniform curricula choose from (unique, a subset of the grid). Default None: all."""
    seed: int = 0
    """Seed of the curriculum's random generator (>= 0): choices and the random ordering. Default 0."""

    def __post_init__(self) -> None:
        if isinstance(self.subtasks, list):
            object.__setattr__(self, "subtasks", tuple(self.subtasks))
        self.validate()

    def validate(self) -> None:
        """Raise ValueError with a one-line message naming the first bad field and its allowed values."""
        _check(self.name in NAMES, "name", f"one of {', '.join(NAMES)}", self.name)
        _check(isinstance(self.trajectory, str) and self.trajectory != "", "trajectory",
               "a trajectory name such as A, B or C", self.trajectory)
        _check(_is_int(self.pacing) and self.pacing > 0, "pacing", "an integer > 0 (frames)", self.pacing)
        _check(self.ordering in ORDERINGS, "ordering", f"one of {', '.join(ORDERINGS)}", self.ordering)
        _check(_is_real(self.alpha) and 0.0 < self.alpha <= 1.0, "alpha", "a number in (0, 1]", self.alpha)
        _check(_is_real(self.tau) and self.tau > 0.0, "tau", "a finite number > 0", self.tau)
        _check(self.epsilon is None or (_is_real(self.epsilon) and 0.0 <= self.epsilon <= 1.0),
               "epsilon", "None or a number in [0, 1]", self.epsilon)
        _check(isinstance(self.use_abs, bool), "use_abs", "true or false", self.use_abs)
        _check(_is_int(self.window) and self.window >= 2, "window", "an integer >= 2", self.window)
        _check(self.window_frames is None or (_is_int(self.window_frames) and self.window_frames >= 1),
               "window_frames", "None or an integer >= 1 (frames)", self.window_frames)
        _check(_is_int(self.episodes_per_decision) and self.episodes_per_decision >= 1,
               "episodes_per_decision", "an integer >= 1", self.episodes_per_decision)
        _check(self.teacher_frames is None or (_is_int(self.teacher_frames) and self.teacher_frames >= 0),
               "teacher_frames", "None or an integer >= 0 (frames)", self.teacher_frames)
        _check(self.subtasks is None or (
            isinstance(self.subtasks, tuple) and len(self.subtasks) > 0
            and all(isinstance(s, str) for s in self.subtasks) and len(set(self.subtasks)) == len(self.subtasks)),
            "subtasks", "None or a non-empty list of distinct subtask ids", self.subtasks)
        _check(_is_int(self.seed) and self.seed >= 0, "seed", "an integer >= 0", self.seed)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(ok: bool, field: str, allowed: str, value: Any) -> None:
    if not ok:
        raise ValueError(f"curriculum.{field} must be {allowed}, got {value!r}")


class Curriculum(ABC):
    """Chooses the next subtask for a worker from the episode results seen so far."""

    name: str

    @abstractmethod
    def update(self, result: EpisodeResult) -> float | None:
        """Learn from one episode; return the teacher reward it produced (None if none)."""

    @abstractmethod
    def next(self, worker: str, frames: int) -> Decision:
        """The next assignment for `worker`, given the frames the learner has trained on."""

    @property
    @abstractmethod
    def step(self) -> int:
        """Teacher step: the number of episode results seen."""

    @abstractmethod
    def state_dict(self) -> dict:
        """Everything needed to continue exactly, as msgpack/JSON-able values."""

    @abstractmethod
    def load_state_dict(self, d: dict) -> None:
        """Restore a `state_dict`; future decisions equal those the saved curriculum would make."""


class _Base(Curriculum):
    """Shared bookkeeping: result checks, teacher step, per-worker last reward, handover, RNG."""

    def __init__(self, cfg: CurriculumConfig, *, subtasks: Sequence[str], target: str, arms: Sequence[str]):
        self.name = cfg.name
        self.cfg = cfg
        self.all = tuple(subtasks)
        self.target = target
        self.arms = tuple(arms)
        self._rng = np.random.default_rng(cfg.seed)
        self._step = 0
        self._last_reward: dict[str, float | None] = {}

    @property
    def step(self) -> int:
        return self._step

    def update(self, result: EpisodeResult) -> float | None:
        if result.subtask not in self.all:
            raise ValueError(f"episode of unknown subtask {result.subtask!r}; known: {', '.join(self.all)}")
        if not (_is_real(result.ret)):
            raise ValueError(f"episode return must be a finite number, got {result.ret!r}")
        self._step += 1
        # Episodes outside the choice set (e.g. the target after a handover, for a teacher
        # over a subset) still count as teacher steps but teach nothing.
        reward = self._learn(result.subtask, float(result.ret), result.frames) if result.subtask in self.arms else None
        self._last_reward[result.worker] = reward
        return reward

    def next(self, worker: str, frames: int) -> Decision:
        if not _is_int(frames) or frames < 0:
            raise ValueError(f"frames must be an integer >= 0, got {frames!r}")
        reward = self._last_reward.get(worker)
        # Paper fig. 7: the teacher leads for a frame budget, then the target task is trained.
        if self.cfg.teacher_frames is not None and frames >= self.cfg.teacher_frames:
            return Decision(self.target, self.cfg.episodes_per_decision, reward, self._values(), self._one_hot(self.target))
        subtask, q, probs = self._choose(frames)
        return Decision(subtask, self._episodes(), reward, q, probs)

    def state_dict(self) -> dict:
        return {
            "name": self.name,
            "arms": list(self.arms),
            "step": self._step,
            "last_reward": dict(self._last_reward),
            "rng": bandits.rng_state(self._rng),
            "algo": self._state(),
        }

    def load_state_dict(self, d: dict) -> None:
        if d["name"] != self.name or set(d["arms"]) != set(self.arms):
            raise ValueError(f"state of curriculum {d['name']!r} over {list(d['arms'])} cannot load into "
                             f"{self.name!r} over {list(self.arms)}")
        self._step = int(d["step"])
        self._last_reward = {str(w): (None if r is None else float(r)) for w, r in d["last_reward"].items()}
        bandits.set_rng_state(self._rng, d["rng"])
        self._load(d["algo"])

    def _one_hot(self, subtask: str) -> dict[str, float]:
        return {s: float(s == subtask) for s in self.all}

    def _probs(self, p: np.ndarray) -> dict[str, float]:
        by_arm = dict(zip(self.arms, p.tolist()))
        return {s: by_arm.get(s, 0.0) for s in self.all}

    def _episodes(self) -> int:
        return self.cfg.episodes_per_decision

    # Hooks; the defaults suit curricula that learn nothing.
    def _learn(self, subtask: str, ret: float, frames: int) -> float | None:
        return None

    def _values(self) -> dict[str, float]:
        return {}

    def _state(self) -> dict:
        return {}

    def _load(self, d: dict) -> None:
        pass

    @abstractmethod
    def _choose(self, frames: int) -> tuple[str, dict[str, float], dict[str, float]]:
        """(subtask, q, probs) before any handover."""


class TargetCurriculum(_Base):
    """The baseline: the target task from the start."""

    def _choose(self, frames):
        return self.target, {}, self._one_hot(self.target)


class UniformCurriculum(_Base):
    """Uniform over the subtask set: Matiisen et al.'s baseline."""

    def _choose(self, frames):
        k = int(self._rng.integers(len(self.arms)))
        return self.arms[k], {}, self._probs(np.full(len(self.arms), 1.0 / len(self.arms)))


class ManualCurriculum(_Base):
    """Paper 3.2: a trajectory's subtasks in a fixed order, `pacing` learner frames each, then the target."""

    def __init__(self, cfg, *, subtasks, target, order: Sequence[str]):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=order)
        self.order = tuple(order)

    def _choose(self, frames):
        k = frames // self.cfg.pacing
        subtask = self.order[k] if k < len(self.order) else self.target
        return subtask, {}, self._one_hot(subtask)

    def _state(self):
        return {"order": list(self.order)}

    def _load(self, d):
        # The saved order wins: a random ordering survives a restart with another seed.
        self.order = self.arms = tuple(d["order"])


class _QCurriculum(_Base):
    """Matiisen alg. 1-3: a per-subtask reward feeds Q's moving average; choices from Q."""

    def __init__(self, cfg, *, subtasks, target, arms):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=arms)
        self._q = {s: 0.0 for s in self.arms}

    def _learn(self, subtask, ret, frames):
        r = self._reward(subtask, ret, frames)
        if r is not None:
            self._q[subtask] = bandits.ema_update(self._q[subtask], r, self.cfg.alpha)
        return r

    def _choose(self, frames):
        q = np.array([self._q[s] for s in self.arms])
        p = bandits.selection_probs(q, tau=self.cfg.tau, epsilon=self.cfg.epsilon, use_abs=self.cfg.use_abs)
        k = int(self._rng.choice(len(self.arms), p=p))
        return self.arms[k], self._values(), self._probs(p)

    def _values(self):
        return dict(self._q)

    def _state(self):
        return {"q": dict(self._q), **self._reward_state()}

    def _load(self, d):
        self._q = {s: float(d["q"][s]) for s in self.arms}
        self._load_reward_state(d)

    @abstractmethod
    def _reward(self, subtask: str, ret: float, frames: int) -> float | None: ...

    @abstractmethod
    def _reward_state(self) -> dict: ...

    @abstractmethod
    def _load_reward_state(self, d: dict) -> None: ...


class OnlineCurriculum(_QCurriculum):
    """Matiisen alg. 1: r_t = x_t - x_{t'}.

    A subtask's first return is compared with 0: an untrained student scores about 0
    everywhere, so this is its best prior, it gives the first episode a reward (rather than
    wasting it) and it matches Matiisen et al.'s code (previous scores start at zero).
    """

    def __init__(self, cfg, *, subtasks, target, arms):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=arms)
        self._prev: dict[str, float] = {}

    def _reward(self, subtask, ret, frames):
        r = bandits.online_reward(ret, self._prev.get(subtask, 0.0))
        self._prev[subtask] = ret
        return r

    def _reward_state(self):
        return {"prev": dict(self._prev)}

    def _load_reward_state(self, d):
        self._prev = {s: float(x) for s, x in d["prev"].items()}


class WindowCurriculum(_QCurriculum):
    """Matiisen alg. 3: r_t = slope of the subtask's last N returns against their teacher steps;
    with `window_frames`, of its returns in that many learner frames, against the frames.

    Without two distinct times there is no slope: the update returns None and Q stays as it is.
    """

    def __init__(self, cfg, *, subtasks, target, arms):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=arms)
        self._hist: dict[str, list[list[float]]] = {s: [] for s in self.arms}  # [[time, return], ...]

    def _reward(self, subtask, ret, frames):
        h = self._hist[subtask]
        if self.cfg.window_frames is None:
            h.append([self._step, ret])
            del h[: -self.cfg.window]
        else:
            h.append([frames, ret])
            first = next(i for i, (t, _) in enumerate(h) if t > frames - self.cfg.window_frames)
            del h[: min(first, len(h) - 2)]  # a lone episode in the window keeps the one before it
        t, x = zip(*h)
        if len(set(t)) < 2:
            return None
        return bandits.regression_slope(t, x)

    def _reward_state(self):
        return {"hist": {s: [list(p) for p in h] for s, h in self._hist.items()}}

    def _load_reward_state(self, d):
        self._hist = {s: [[int(t), float(x)] for t, x in d["hist"][s]] for s in self.arms}


class NaiveCurriculum(_QCurriculum):
    """Matiisen alg. 2: each decision asks for N episodes; once N returns of a subtask are in,
    r = slope of those returns against their order, and the batch starts afresh.

    Workers run interleaved, so the N returns are gathered per subtask, not per decision.
    """

    def __init__(self, cfg, *, subtasks, target, arms):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=arms)
        self._batch: dict[str, list[float]] = {s: [] for s in self.arms}

    def _episodes(self):
        return self.cfg.window

    def _reward(self, subtask, ret, frames):
        b = self._batch[subtask]
        b.append(ret)
        if len(b) < self.cfg.window:
            return None
        r = bandits.regression_slope(range(len(b)), b)
        b.clear()
        return r

    def _reward_state(self):
        return {"batch": {s: list(b) for s, b in self._batch.items()}}

    def _load_reward_state(self, d):
        self._batch = {s: [float(x) for x in d["batch"][s]] for s in self.arms}


class SamplingCurriculum(_Base):
    """Matiisen alg. 4 (paper 3.3): buffers of the last N online rewards, Thompson-like choice.

    Rewards are those of the online algorithm, the first one again relative to 0.
    """

    def __init__(self, cfg, *, subtasks, target, arms):
        super().__init__(cfg, subtasks=subtasks, target=target, arms=arms)
        self._prev: dict[str, float] = {}
        self._buf: dict[str, list[float]] = {s: [] for s in self.arms}

    def _learn(self, subtask, ret, frames):
        r = bandits.online_reward(ret, self._prev.get(subtask, 0.0))
        self._prev[subtask] = ret
        b = self._buf[subtask]
        b.append(r)
        del b[: -self.cfg.window]
        return r

    def _choose(self, frames):
        k, draws = bandits.sample_buffers([self._buf[s] for s in self.arms], self._rng, use_abs=self.cfg.use_abs)
        q = {s: x for s, x in zip(self.arms, draws) if x is not None}
        return self.arms[k], q, self._one_hot(self.arms[k])

    def _state(self):
        return {"prev": dict(self._prev), "buf": {s: list(b) for s, b in self._buf.items()}}

    def _load(self, d):
        self._prev = {s: float(x) for s, x in d["prev"].items()}
        self._buf = {s: [float(x) for x in d["buf"][s]] for s in self.arms}


_BANDITS = {"online": OnlineCurriculum, "window": WindowCurriculum, "naive": NaiveCurriculum,
            "sampling": SamplingCurriculum, "uniform": UniformCurriculum}


def make_curriculum(
    cfg: CurriculumConfig, *, subtasks: Sequence[str], target: str, trajectories: Mapping[str, Sequence[str]]
) -> Curriculum:
    """Build the curriculum `cfg.name` over a subtask grid; ValueError names the field that does not fit."""
    subtasks = tuple(subtasks)
    _check(target in subtasks, "target", f"one of {', '.join(subtasks)}", target)
    _check(cfg.trajectory in trajectories, "trajectory", f"one of {', '.join(trajectories)}", cfg.trajectory)
    arms = subtasks if cfg.subtasks is None else cfg.subtasks
    _check(set(arms) <= set(subtasks), "subtasks", f"a subset of {', '.join(subtasks)}", cfg.subtasks)
    if cfg.name == "target":
        return TargetCurriculum(cfg, subtasks=subtasks, target=target, arms=(target,))
    if cfg.name == "manual":
        traj = tuple(trajectories[cfg.trajectory])
        _check(set(traj) <= set(subtasks), "trajectory", f"a trajectory over {', '.join(subtasks)}", traj)
        if cfg.ordering == "regular":
            order = traj
        elif cfg.ordering == "anti":
            order = traj[::-1]
        else:
            order = tuple(traj[i] for i in random_order(len(traj), cfg.seed))
        return ManualCurriculum(cfg, subtasks=subtasks, target=target, order=order)
    return _BANDITS[cfg.name](cfg, subtasks=subtasks, target=target, arms=arms)


def make_curriculum_from_grid(cfg: CurriculumConfig, grid: Any) -> Curriculum:
    """`make_curriculum` over a grid object with `.ids`, `.target` and `.trajectories` (common.env.subtasks)."""
    return make_curriculum(cfg, subtasks=grid.ids, target=grid.target, trajectories=grid.trajectories)
