"""The evaluator's rules for which weights it evaluates, apart from the network and the files.

A mark is a learner frame count to evaluate at: every multiple of `eval_every`, and the budget
(`max_frames`) where it is no multiple. The first weights at or past a mark are that mark's.
`MarkGate` decides on arrival, in zenoh's callback, which payloads are worth decoding;
`Backlog` keeps the weights of marks not yet evaluated, in order, and knows when the last mark
is done; `lifted` says when the evaluations may take CPU from training. `services/evaluator` feeds
them from zenoh and the disk; tests drive them directly.
"""

from __future__ import annotations

import collections
import threading

import msgpack

from common.wire import messages


def next_mark(frames: int, every: int, budget: int = 0) -> int:
    """The next frame count to evaluate at: the first multiple of `every` strictly above `frames`,
    or the budget (max_frames) where that comes first, so that the final weights are always a mark."""
    mark = (frames // every + 1) * every
    return min(mark, budget) if frames < budget else mark


def frames_of(payload: bytes) -> int | None:
    """A cheap look at a weights payload's frames (0.05 ms against 2 ms for a full decode).

    Only weights that reach the next mark are then decoded and validated in full; a payload
    skipped on this look is never used, so nothing unvalidated reaches an evaluation.
    """
    try:
        frames = msgpack.unpackb(payload, raw=False).get("frames")
    except Exception:  # garbage: the full decode names the problem
        return None
    return frames if isinstance(frames, int) and not isinstance(frames, bool) else None


class MarkGate:
    """Decides on arrival, in zenoh's callback, which weights payloads reach the main loop.

    It lets through the first payload at or past its mark and moves the mark past it, so every
    mark gets its own weights however long the main loop is kept from running (with only the
    newest weights kept, one message could pass two marks and one would be lost). Payloads whose
    frames cannot be read pass too: the full decode names what is wrong with them.
    """

    def __init__(self, mark: int, every: int, budget: int = 0):
        self.every = every
        self.budget = budget
        self._mark = mark
        self._lock = threading.Lock()

    def __call__(self, payload: bytes) -> bool:
        frames = frames_of(payload)
        if frames is None:
            return True
        with self._lock:
            if frames < self._mark:
                return False
            self._mark = next_mark(frames, self.every, self.budget)
            return True

    def reset(self, mark: int) -> None:
        """Wait for `mark` from now on: the main loop's own mark, after weights set aside on disk
        were taken back, or after a payload let through failed its full decode (its frames were not to be trusted)."""
        with self._lock:
            self._mark = mark


class Backlog:
    """The weights kept for marks, evaluated one at a time in the order of their frames.

    `keep` takes weights at or past the mark and moves the mark past them; once weights at or past
    the budget are kept the backlog is `final` and takes nothing more. `start` hands out the next
    weights to evaluate, `finish` gives back the ones evaluated, and `requeue` puts the ones being
    evaluated back first (their evaluation was cut short). `over` once the final mark is evaluated.
    """

    def __init__(self, mark: int, every: int, budget: int = 0):
        self.mark, self.every, self.budget = mark, every, budget
        self.final = False
        self.busy: messages.Weights | None = None
        self._busy_payload = b""
        self._waiting: collections.deque[tuple[messages.Weights, bytes]] = collections.deque()

    def reaches(self, frames: int | None) -> bool:
        """Weights with these frames would be kept (None: not known yet, decode them to see)."""
        return not self.final and (frames is None or frames >= self.mark)

    def keep(self, weights: messages.Weights, payload: bytes) -> None:
        if not self.reaches(weights.frames):
            raise ValueError(f"weights at {weights.frames} frames do not reach the mark {self.mark}")
        self._waiting.append((weights, payload))
        self.mark = next_mark(weights.frames, self.every, self.budget)
        self.final = bool(self.budget) and weights.frames >= self.budget

    def start(self) -> bytes | None:
        """The payload to evaluate next, None while one is being evaluated or none waits."""
        if self.busy is not None or not self._waiting:
            return None
        self.busy, self._busy_payload = self._waiting.popleft()
        return self._busy_payload

    def finish(self) -> messages.Weights:
        """The weights whose evaluation just ended."""
        if self.busy is None:
            raise RuntimeError("no evaluation is running")
        done, self.busy = self.busy, None
        return done

    def requeue(self) -> None:
        if self.busy is not None:
            self._waiting.appendleft((self.busy, self._busy_payload))
            self.busy = None

    def __len__(self) -> int:
        """Marks not yet evaluated, the one being evaluated included."""
        return len(self._waiting) + (self.busy is not None)

    @property
    def over(self) -> bool:
        return self.final and not len(self)


def lifted(waiting: int, final: bool, now: bool, max_behind: int) -> bool:
    """Whether the evaluations run at the evaluator's own priority instead of on idle CPU only.

    `waiting`: marks not yet evaluated (the one being evaluated included); `final`: training is over
    (nothing left to protect); `now`: whether they run lifted already. A run that keeps both cores
    busy (the learner's 2 threads, then the workers) leaves next to no idle CPU, and the marks would
    pile up for as long as it trains; past `max_behind` (0: never) the evaluations take a share
    until one mark is left, then go back to idle CPU.
    """
    if final:
        return waiting > 1 or now
    if not max_behind:
        return False
    return waiting > 1 if now else waiting > max_behind
