"""The teacher's settings (`[curriculum]`), validated on construction."""

from __future__ import annotations

from dataclasses import dataclass

from common.curricula.checks import check, is_int, is_real
from common.curricula.registry import NAMES, teacher_class

ORDERINGS = ("regular", "anti", "random")


@dataclass(frozen=True, kw_only=True)
class CurriculumConfig:
    """Settings of the teacher's curriculum; validated on construction."""

    name: str = "target"
    """One of NAMES (common.curricula.registry), or "module:Class" for a teacher of your own. Default
    "target": the paper's baseline, the target task from the start."""
    trajectory: str = "A"
    """Manual curriculum's trajectory, a key of the grid's trajectories (A, B, C). Default A (paper fig. 3)."""
    pacing: int = 300_000
    """Manual: learner frames per subtask (> 0). Default 300K, the smallest the paper compares (3.2, fig. 5)."""
    ordering: str = "regular"
    """Manual: "regular" (increasing complexity), "anti" (decreasing) or "random" (seeded). Default regular (paper 3.2)."""
    advance_at: float | None = None
    """Manual: move on from a subtask once the success rate of its last `advance_window` training episodes
    reaches this, in (0, 1]; `pacing` is then the most frames a subtask gets. Default None: the paper's
    fixed pacing."""
    advance_window: int = 200
    """Manual with advance_at: training episodes of the current subtask its success rate is taken over (>= 1). Default 200."""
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
        check(isinstance(self.name, str), "name", f"one of {', '.join(NAMES)} or module:Class", self.name)
        if self.name not in NAMES:
            teacher_class(self.name)  # a module:Class teacher must import and be a Curriculum
        check(isinstance(self.trajectory, str) and self.trajectory != "", "trajectory",
               "a trajectory name such as A, B or C", self.trajectory)
        check(is_int(self.pacing) and self.pacing > 0, "pacing", "an integer > 0 (frames)", self.pacing)
        check(self.ordering in ORDERINGS, "ordering", f"one of {', '.join(ORDERINGS)}", self.ordering)
        check(self.advance_at is None or (is_real(self.advance_at) and 0.0 < self.advance_at <= 1.0),
              "advance_at", "None or a number in (0, 1]", self.advance_at)
        check(is_int(self.advance_window) and self.advance_window >= 1, "advance_window", "an integer >= 1",
              self.advance_window)
        check(is_real(self.alpha) and 0.0 < self.alpha <= 1.0, "alpha", "a number in (0, 1]", self.alpha)
        check(is_real(self.tau) and self.tau > 0.0, "tau", "a finite number > 0", self.tau)
        check(self.epsilon is None or (is_real(self.epsilon) and 0.0 <= self.epsilon <= 1.0),
               "epsilon", "None or a number in [0, 1]", self.epsilon)
        check(isinstance(self.use_abs, bool), "use_abs", "true or false", self.use_abs)
        check(is_int(self.window) and self.window >= 2, "window", "an integer >= 2", self.window)
        check(self.window_frames is None or (is_int(self.window_frames) and self.window_frames >= 1),
               "window_frames", "None or an integer >= 1 (frames)", self.window_frames)
        check(is_int(self.episodes_per_decision) and self.episodes_per_decision >= 1,
               "episodes_per_decision", "an integer >= 1", self.episodes_per_decision)
        check(self.teacher_frames is None or (is_int(self.teacher_frames) and self.teacher_frames >= 0),
               "teacher_frames", "None or an integer >= 0 (frames)", self.teacher_frames)
        check(self.subtasks is None or (
            isinstance(self.subtasks, tuple) and len(self.subtasks) > 0
            and all(isinstance(s, str) for s in self.subtasks) and len(set(self.subtasks)) == len(self.subtasks)),
            "subtasks", "None or a non-empty list of distinct subtask ids", self.subtasks)
        check(is_int(self.seed) and self.seed >= 0, "seed", "an integer >= 0", self.seed)
