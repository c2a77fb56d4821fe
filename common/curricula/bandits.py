"""The maths of the Teacher-Student curricula (Matiisen et al., arXiv 1707.00183; paper 3.3).

Plain functions over floats and numpy arrays; the curricula in `common.curricula.curricula` keep the
state and call these. Algorithm numbers refer to Matiisen et al.: 1 online, 2 naive,
3 window, 4 sampling.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def online_reward(ret: float, prev_ret: float) -> float:
    """Teacher reward of the online and sampling algorithms: r_t = x_t - x_{t'}.

    Paper 3.3 / Matiisen alg. 1: `prev_ret` is the return of this subtask the last time it
    was trained.
    """
    return ret - prev_ret


def regression_slope(t: Sequence[float], x: Sequence[float]) -> float:
    """Least-squares slope of x against t (Matiisen alg. 2 and 3: the learning-curve slope).

    slope = sum((t - mean t)(x - mean x)) / sum((t - mean t)^2); needs two distinct t.
    """
    tt = np.asarray(t, dtype=np.float64)
    xx = np.asarray(x, dtype=np.float64)
    if tt.shape != xx.shape or tt.ndim != 1:
        raise ValueError(f"t and x must be 1-D of equal length, got {tt.shape} and {xx.shape}")
    tc = tt - tt.mean()
    denom = float(tc @ tc)
    if denom == 0.0:
        raise ValueError("regression_slope needs at least two distinct timestamps")
    return float(tc @ (xx - xx.mean()) / denom)


def ema_update(q: float, reward: float, alpha: float) -> float:
    """Q_{t+1}(u_t) = alpha r_t + (1 - alpha) Q_t(u_t) (paper 3.3; Matiisen alg. 1-3)."""
    return alpha * reward + (1.0 - alpha) * q


def boltzmann(q: np.ndarray, tau: float) -> np.ndarray:
    """p(u) = exp(Q(u)/tau) / sum_k exp(Q(u_k)/tau) (paper 3.3).

    Shifting by max Q leaves p unchanged and keeps exp from overflowing at small tau.
    """
    z = np.exp((q - q.max()) / tau)
    return z / z.sum()


def epsilon_greedy(q: np.ndarray, epsilon: float) -> np.ndarray:
    """(1 - epsilon) on argmax Q (split evenly between ties), epsilon spread uniformly.

    Matiisen et al. 3.1 offer it beside Boltzmann; the probabilities (not just a choice) are
    returned so that every decision publishes the distribution it was drawn from.
    """
    best = q == q.max()
    return (1.0 - epsilon) * best / best.sum() + epsilon / q.size


def selection_probs(q: np.ndarray, *, tau: float, epsilon: float | None, use_abs: bool) -> np.ndarray:
    """The teacher's policy over subtasks from Q: Boltzmann, or epsilon-greedy if epsilon is set.

    use_abs selects on |Q| (Matiisen 3: a subtask being forgotten has a negative slope and is
    worth revisiting as much as one being learnt).
    """
    v = np.abs(q) if use_abs else q
    return boltzmann(v, tau) if epsilon is None else epsilon_greedy(v, epsilon)


def sample_buffers(
    buffers: Sequence[Sequence[float]], rng: np.random.Generator, *, use_abs: bool
) -> tuple[int, list[float | None]]:
    """Matiisen alg. 4: draw one recent reward from each buffer, pick the largest (|r| with use_abs).

    An empty buffer is picked first (the paper's "if |D(a)| = 0 then r = 1": an untried subtask
    beats any sampled reward); ties, among empty buffers or equal draws, are broken at random so
    that many workers asking at once spread out. Returns the index and the draws (None if empty).
    """
    empty = [i for i, b in enumerate(buffers) if len(b) == 0]
    if empty:
        draws: list[float | None] = [None] * len(buffers)
        for i, b in enumerate(buffers):
            if b:
                draws[i] = float(b[rng.integers(len(b))])
        return int(empty[rng.integers(len(empty))]), draws
    draws = [float(b[rng.integers(len(b))]) for b in buffers]
    score = np.abs(draws) if use_abs else np.asarray(draws)
    best = np.flatnonzero(score == score.max())
    return int(best[rng.integers(best.size)]), draws


def rng_state(rng: np.random.Generator) -> dict:
    """The generator's state as msgpack-able values.

    PCG64's 128-bit integers overflow msgpack's 64-bit ints, so they travel as decimal strings.
    """
    st = rng.bit_generator.state
    return {
        "bit_generator": st["bit_generator"],
        "state": str(st["state"]["state"]),
        "inc": str(st["state"]["inc"]),
        "has_uint32": int(st["has_uint32"]),
        "uinteger": int(st["uinteger"]),
    }


def set_rng_state(rng: np.random.Generator, d: dict) -> None:
    """Inverse of `rng_state`: the generator continues with the same future draws."""
    rng.bit_generator.state = {
        "bit_generator": d["bit_generator"],
        "state": {"state": int(d["state"]), "inc": int(d["inc"])},
        "has_uint32": int(d["has_uint32"]),
        "uinteger": int(d["uinteger"]),
    }
