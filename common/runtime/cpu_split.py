"""Where a worker's CPU goes: CPU seconds per phase of its loop, and the shares they make.

The worker reports them as `cpu/*` metrics (docs/metrics.md); `tscl monitor` and `tscl bench
worker` turn them into shares. Kept apart from the worker so that readers need no torch.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

CPU_PHASES = ("collect", "receive", "send")
"""Parts of the worker's loop whose CPU it reports (`cpu/<phase>_s`)."""


class CpuSplit:
    """CPU seconds of this loop's thread per phase, and of the whole process, since `start`.

    `time.thread_time` counts only this thread's CPU, so waiting for weights costs nothing; the
    process's CPU beyond this thread is zenoh's own threads (network I/O and the inboxes'
    callbacks).
    """

    def __init__(self):
        self.start()

    def start(self) -> None:
        """Count from now (what was spent before, such as waiting for the first weights, is dropped)."""
        self.spent = dict.fromkeys(CPU_PHASES, 0.0)
        self._thread0, self._process0 = time.thread_time(), time.process_time()

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        t = time.thread_time()
        try:
            yield
        finally:
            self.spent[name] += time.thread_time() - t

    def values(self) -> dict[str, float]:
        thread, process = time.thread_time() - self._thread0, time.process_time() - self._process0
        return {**{f"cpu/{k}_s": v for k, v in self.spent.items()},
                "cpu/loop_s": thread, "cpu/process_s": process}


def cpu_shares(values: dict[str, float]) -> dict[str, float]:
    """A worker's `cpu/*` metrics as shares of its process's CPU: collect, receive, send, zenoh
    threads, the rest of the loop, and transport (receive + send + zenoh threads)."""
    process = values["cpu/process_s"]
    if not process > 0:
        raise ValueError("no CPU time measured yet")
    out = {p: values[f"cpu/{p}_s"] / process for p in CPU_PHASES}
    out["zenoh_threads"] = (process - values["cpu/loop_s"]) / process
    out["rest"] = (values["cpu/loop_s"] - sum(values[f"cpu/{p}_s"] for p in CPU_PHASES)) / process
    out["transport"] = out["receive"] + out["send"] + out["zenoh_threads"]
    return out
