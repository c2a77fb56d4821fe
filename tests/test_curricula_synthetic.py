"""Curricula against a synthetic student (no environment), and the fixed schedules frame by frame."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from common.curricula.base import EpisodeResult
from common.curricula.config import CurriculumConfig
from common.curricula.curricula import make_curriculum

IDS = tuple(f"M{m}S{s}" for m in (1, 2, 3) for s in (1, 2, 3))
TRAJ = {
    "A": ("M1S1", "M2S1", "M3S1", "M3S2", "M3S3"),
    "B": ("M1S1", "M2S1", "M2S2", "M3S2", "M3S3"),
    "C": ("M1S1", "M1S2", "M1S3", "M2S3", "M3S3"),
}


class ChainStudent:
    """K subtasks in a chain. Subtask k's return is 1 - exp(-n_k / scale) in its own practice
    count n_k, plus Gaussian noise; practice counts only once subtask k-1 has reached `unlock`
    (subtask 0 at once), so exactly one subtask at a time is worth practising, apart from short
    overlaps. Returns rise only while practised and saturate at 1.
    """

    def __init__(self, k: int, seed: int, *, scale=15.0, unlock=0.8, noise=0.01):
        self.n = np.zeros(k)
        self.scale, self.unlock, self.noise = scale, unlock, noise
        self.rng = np.random.default_rng(seed)

    def level(self, n):
        return 1.0 - np.exp(-np.asarray(n) / self.scale)

    def unlocked(self) -> np.ndarray:
        lv = self.level(self.n)
        return np.concatenate([[True], lv[:-1] >= self.unlock])

    def gains(self) -> np.ndarray:
        """Expected return gained by one more episode of each subtask."""
        return np.where(self.unlocked(), self.level(self.n + 1) - self.level(self.n), 0.0)

    def practise(self, k: int) -> float:
        if self.unlocked()[k]:
            self.n[k] += 1
            x = self.level(self.n[k])
        else:
            x = 0.0
        return float(x + self.noise * self.rng.standard_normal())


# An episode that raises the return by less than this is no longer "improving" (the curve has
# saturated); at scale 15 that is after about 50 episodes, at a level of about 0.97.
IMPROVING = 2e-3
K = 4
STEPS = 400
WINDOW = 50


def teach(cfg: CurriculumConfig, seed: int):
    """One worker, one episode per decision. Returns picks, improving mask per step, final levels."""
    arms = tuple(f"T{k}" for k in range(K))
    cur = make_curriculum(cfg, subtasks=arms, target=arms[-1], trajectories={"A": arms})
    student = ChainStudent(K, 1_000 + seed)
    picks, improving, on_improving = [], [], []
    for _ in range(STEPS):
        g = student.gains()
        d = cur.next("w0", 0)
        k = arms.index(d.subtask)
        picks.append(k)
        improving.append(bool(g.max() > IMPROVING))
        on_improving.append(bool(g[k] > IMPROVING))
        x = student.practise(k)
        cur.update(EpisodeResult(worker="w0", subtask=d.subtask, ret=x, success=x > 0.5, length=1, frames=0))
    return np.array(picks), np.array(improving), np.array(on_improving), student.level(student.n)


# The temperature is matched to this student's per-episode gains (0.002 .. 0.065): Matiisen et
# al.'s 0.0004 would make Boltzmann nearly greedy here. Window selects on |Q| (Matiisen 3): a
# noisy negative slope would otherwise bury a freshly unlocked subtask.
TEACHERS = {
    "online": (CurriculumConfig(name="online", tau=0.002), 0.8),
    "window": (CurriculumConfig(name="window", tau=0.002, use_abs=True), 0.55),
}
SEEDS = range(4)


def modes_per_window(picks: np.ndarray, improving: np.ndarray) -> list[int]:
    """The most picked subtask in each full window of steps while some subtask still improves."""
    learnt = int(np.argmin(improving)) if not improving.all() else STEPS
    return [int(np.bincount(picks[i : i + WINDOW], minlength=K).argmax()) for i in range(0, learnt - WINDOW + 1, WINDOW)]


@pytest.mark.parametrize("teacher", TEACHERS)
def test_teacher_practises_the_improving_subtask_and_moves_on(teacher):
    base, min_share = TEACHERS[teacher]
    shares = []
    for seed in SEEDS:
        picks, improving, on_improving, levels = teach(replace(base, seed=seed), seed)
        # The whole chain is learnt within the budget: the teacher moved on after each saturation.
        assert levels.min() > 0.9, (seed, levels)
        # Share of picks on a subtask that is still improving, while one exists (uniform: ~0.4).
        share = on_improving[improving].mean()
        shares.append(share)
        assert share > min_share - 0.05, (seed, share)
        # Per window of 50 steps the most practised subtask never goes back down the chain and
        # walks it from the first to (nearly) the last: practice shifts as each one saturates.
        modes = modes_per_window(picks, improving)
        assert modes == sorted(modes) and modes[0] == 0 and modes[-1] >= K - 2, (seed, modes)
    assert np.mean(shares) > min_share, shares


def test_sampling_practises_the_improving_subtask():
    # Sampling explores only through its noisy buffers; a subtask tried while still locked keeps
    # one stale reward until it wins a draw again, which can take long (Matiisen alg. 4 has no
    # other exploration). Hence a statement over seeds rather than per seed.
    shares, learnt = [], 0
    for seed in range(8):
        picks, improving, on_improving, levels = teach(CurriculumConfig(name="sampling", seed=seed), seed)
        shares.append(on_improving[improving].mean())
        learnt += levels.min() > 0.9
        assert modes_per_window(picks, improving)[0] == 0
    assert np.median(shares) > 0.55 and learnt >= 6, (shares, learnt)


def test_uniform_baseline_is_slower_than_the_teachers():
    shares, levels = [], []
    for seed in SEEDS:
        _, improving, on_improving, lv = teach(CurriculumConfig(name="uniform", seed=seed), seed)
        shares.append(on_improving[improving].mean())
        levels.append(lv.min())
    # Uniform sampling wastes most episodes on locked or saturated subtasks and does not finish
    # the chain in the same budget; this is what the teacher tests above beat.
    assert np.mean(shares) < 0.45 and max(levels) < 0.9, (shares, levels)


# --- fixed schedules -----------------------------------------------------------------------


def make(**kw):
    return make_curriculum(CurriculumConfig(**kw), subtasks=IDS, target="M3S3", trajectories=TRAJ)


def schedule(c, frames):
    return [c.next("w0", f).subtask for f in frames]


def boundaries(pacing: int, n: int = 5) -> list[int]:
    """The last frame of each segment and the first of the next: 0, p-1, p, 2p-1, 2p, ..."""
    return [0] + [f for i in range(1, n + 1) for f in (i * pacing - 1, i * pacing)] + [10**9]


def test_target_is_always_the_target():
    c = make(name="target")
    assert set(schedule(c, boundaries(300_000))) == {"M3S3"}
    d = c.next("w0", 123)
    assert d.probs == {s: float(s == "M3S3") for s in IDS} and d.q == {} and d.episodes == 1


@pytest.mark.parametrize("trajectory", ["A", "B", "C"])
def test_manual_regular_switches_exactly_at_the_pacing_boundaries(trajectory):
    t = TRAJ[trajectory]
    c = make(name="manual", trajectory=trajectory)
    got = schedule(c, boundaries(300_000))
    # frames 0 and 299_999 -> t[0]; 300_000 and 599_999 -> t[1]; ...; 1_500_000 on -> target
    assert got == [t[0], t[0], t[1], t[1], t[2], t[2], t[3], t[3], t[4], t[4], "M3S3", "M3S3"]
    d = c.next("w9", 450_000)  # any worker: the schedule follows the learner's frames only
    assert d.subtask == t[1] and d.probs[t[1]] == 1.0 and sum(d.probs.values()) == 1.0 and d.q == {}


def test_manual_pacing_is_configurable():
    c = make(name="manual", trajectory="B", pacing=400_000)
    assert schedule(c, [399_999, 400_000, 1_999_999, 2_000_000]) == ["M1S1", "M2S1", "M3S3", "M3S3"]


def _episodes(c, subtask, successes, frames=0):
    for s in successes:
        c.update(EpisodeResult(worker="w0", subtask=subtask, ret=0.5 if s else 0.0, success=s, length=10, frames=frames))


def test_manual_with_advance_at_moves_on_once_the_last_window_of_episodes_succeeds_that_often():
    c = make(name="manual", trajectory="A", pacing=1_000_000, advance_at=0.75, advance_window=4)
    _episodes(c, "M1S1", [True, True, True])
    assert c.next("w0", 1_000).subtask == "M1S1"  # 3 episodes: the window is not full yet
    _episodes(c, "M1S1", [False, False])
    assert c.next("w0", 2_000).subtask == "M1S1"  # the last 4: True, True, False, False
    _episodes(c, "M1S1", [True, True])  # the last 4: False, False, True, True
    assert c.next("w0", 2_500).subtask == "M1S1"
    _episodes(c, "M1S1", [True])  # False, True, True, True: 75%
    assert c.next("w0", 3_000).subtask == "M2S1"
    _episodes(c, "M1S1", [True] * 4)  # late episodes of the last subtask teach the new one nothing
    _episodes(c, "M2S1", [True] * 3)
    assert c.next("w0", 4_000).subtask == "M2S1"
    # Its pacing counts from where it started (3,000), not from frame 0.
    assert schedule(c, [1_002_999, 1_003_000]) == ["M2S1", "M3S1"]
    assert c.state_dict()["algo"] == {"order": list(TRAJ["A"]), "stage": 2, "stage_start": 1_003_000, "recent": []}


def test_manual_with_advance_at_and_no_success_keeps_the_fixed_pacing():
    plain = schedule(make(name="manual", trajectory="B"), boundaries(300_000))
    c = make(name="manual", trajectory="B", advance_at=0.9, advance_window=2)
    got = []
    for f in boundaries(300_000):
        _episodes(c, c.next("w0", f).subtask, [False, False])
        got.append(c.next("w0", f).subtask)
    assert got == plain


def test_manual_with_advance_at_resumes_where_it_was():
    a = make(name="manual", trajectory="A", pacing=1_000_000, advance_at=0.5, advance_window=2)
    _episodes(a, "M1S1", [True, True])
    assert a.next("w0", 10).subtask == "M2S1"
    _episodes(a, "M2S1", [True])
    b = make(name="manual", trajectory="A", pacing=1_000_000, advance_at=0.5, advance_window=2)
    b.load_state_dict(a.state_dict())
    for c in (a, b):
        _episodes(c, "M2S1", [False])
    assert [c.next("w0", 20).subtask for c in (a, b)] == ["M3S1", "M3S1"]
    assert a.state_dict() == b.state_dict()


@pytest.mark.parametrize("bad, message", [({"advance_at": 0.0}, "advance_at"), ({"advance_at": 1.5}, "advance_at"),
                                          ({"advance_at": "0.9"}, "advance_at"), ({"advance_window": 0}, "advance_window")])
def test_manual_advance_options_are_checked(bad, message):
    with pytest.raises(ValueError, match=message):
        CurriculumConfig(name="manual", **bad)


def test_manual_anti_reverses_the_trajectory_then_trains_the_target():
    c = make(name="manual", trajectory="C", ordering="anti")
    got = schedule(c, boundaries(300_000))
    assert got == ["M3S3", "M3S3", "M2S3", "M2S3", "M1S3", "M1S3", "M1S2", "M1S2", "M1S1", "M1S1", "M3S3", "M3S3"]


def test_manual_random_is_a_seeded_permutation():
    orders = {}
    for seed in range(6):
        c = make(name="manual", trajectory="A", ordering="random", seed=seed)
        got = schedule(c, boundaries(300_000))
        order = tuple(got[0:10:2])  # first frame of each segment
        assert tuple(got[1:10:2]) == order and got[-2:] == ["M3S3", "M3S3"]  # last frame of each
        assert sorted(order) == sorted(TRAJ["A"])
        assert schedule(make(name="manual", trajectory="A", ordering="random", seed=seed), boundaries(300_000)) == got
        orders[seed] = order
    assert len(set(orders.values())) == len(orders)  # each seed its own order
    assert tuple(TRAJ["A"]) not in orders.values() and tuple(TRAJ["A"][::-1]) not in orders.values()


def test_random_order_lists_every_other_permutation_once():
    from common.curricula.manual import random_order

    orders = [random_order(4, seed) for seed in range(22)]
    assert len(set(orders)) == 22 and set(orders) | {(0, 1, 2, 3), (3, 2, 1, 0)} == set(itertools.permutations(range(4)))
    assert random_order(4, 22) == orders[0]  # beyond the list, it wraps round
    with pytest.raises(ValueError, match="3 to 8 subtasks"):
        random_order(2, 0)


@pytest.mark.parametrize("name", ["online", "window", "sampling", "naive", "uniform", "manual"])
def test_teacher_hands_over_to_the_target_after_teacher_frames(name):
    c = make(name=name, teacher_frames=1_000_000, subtasks=("M1S1", "M1S2"), seed=3)
    before = {c.next("w0", 999_999).subtask for _ in range(40)}
    assert "M3S3" not in before
    for w in ("w0", "w1", "w2"):
        d = c.next(w, 1_000_000)
        assert d.subtask == "M3S3" and d.probs["M3S3"] == 1.0 and sum(d.probs.values()) == 1.0
    assert {c.next("w0", f).subtask for f in (1_000_001, 5_000_000)} == {"M3S3"}
