"""Process habits shared by every service: logging, thread counts, and a stop flag set by signals."""

from __future__ import annotations

import ctypes
import faulthandler
import logging
import os
import signal
import sys
import threading

STOP_WITH_PARENT_ENV = "TSCL_STOP_WITH_PARENT"
"""Set to 1 in a child's environment by a tool that starts it (`tscl experiment`, `tscl sweep`):
the child stops when the tool dies, as `tscl up`'s own children do."""


STOP_WITHIN_S = 30.0
"""How long a service may take to stop after SIGTERM/SIGINT before it exits anyway."""


def setup_process(name: str, threads: int = 1, level: int = logging.INFO,
                  stop_within: float | None = STOP_WITHIN_S) -> threading.Event:
    """Configure logging, torch threads and malloc, and return an Event set by SIGTERM/SIGINT.

    Workers and the learner share two cores, so every process sets its torch thread count
    deliberately instead of letting each one grab every core. A process still running
    `stop_within` seconds after the first signal writes every thread's stack to stderr (its
    log) and exits with status 1 (None: no limit): a stop that hangs in a blocked call would
    otherwise keep an orphan of a killed `tscl up` training for ever, with nobody to kill it.
    """
    import torch

    if os.environ.get(STOP_WITH_PARENT_ENV) == "1":
        stop_with_parent()

    keep_large_buffers()
    torch.set_num_threads(threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only settable once per process, before any parallel work
        pass
    logging.basicConfig(level=level, stream=sys.stderr, format=f"%(asctime)s {name} %(levelname)s %(message)s")
    threading.excepthook = thread_excepthook
    stop = threading.Event()

    def on_signal(signum, _frame):
        logging.getLogger("tscl").info("%s: %s received, stopping", name, signal.Signals(signum).name)
        if stop_within is not None and not stop.is_set():
            faulthandler.dump_traceback_later(stop_within, exit=True, file=sys.stderr)
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
    return stop


def keep_large_buffers() -> bool:
    """Let glibc's malloc keep freed buffers of up to 16 MiB for reuse instead of giving them back
    to the kernel; False where that cannot be set (no glibc).

    Every weights message makes and drops a few 400 KB buffers (the packed values, the msgpack
    output, zenoh's copy). By default each one is a fresh mapping whose pages fault on first use:
    on this VM that cost the learner 1.7-2.2 ms to encode one message instead of 0.7-0.8.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # malloc.h
    return bool(mallopt(m_mmap_threshold, 16 << 20)) and bool(mallopt(m_trim_threshold, 64 << 20))


def stop_with_parent() -> bool:
    """Ask the kernel (Linux) for a SIGTERM when the parent dies, so that the children of a killed
    `tscl up` checkpoint and stop instead of training on as orphans; False where it cannot be asked."""
    parent = os.getppid()
    try:
        prctl = ctypes.CDLL(None).prctl
    except (OSError, AttributeError):
        return False
    pr_set_pdeathsig = 1  # linux/prctl.h
    if prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0) != 0:
        return False
    if os.getppid() != parent:  # the parent died before the request: no signal will come
        os.kill(os.getpid(), signal.SIGTERM)
    return True


def thread_excepthook(args: threading.ExceptHookArgs) -> None:
    """A thread that dies of an OSError logs one line; anything else keeps its traceback.

    TensorBoard's writer thread dies when the disk is full: the run log that owns it counts the
    refused save, logs it and starts a new writer later (common.runtime.runlog), so a traceback per
    outage would only look like a crash.
    """
    if isinstance(args.exc_value, OSError):
        logging.getLogger("tscl").error("thread %s stopped: %s", args.thread.name if args.thread else "?", args.exc_value)
        return
    threading.__excepthook__(args)


def lower_priority(pid: int = 0, *, idle: bool = True, nice: int = 10) -> str:
    """SCHED_IDLE for process `pid` (0: this one) where possible, else `nice` more; returns what was done.

    For work that should only use CPU that training leaves idle (evaluations): a nice value
    alone still takes a share of a core from a worker, and sync rounds wait for the slowest.
    """
    if idle and hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
            return "SCHED_IDLE"
        except OSError:
            pass
    if nice:
        try:
            os.setpriority(os.PRIO_PROCESS, pid, min(19, os.getpriority(os.PRIO_PROCESS, pid) + nice))
            return f"nice +{nice}"
        except OSError:
            pass
    return "normal priority"


def restore_priority(pid: int) -> None:
    """Undo `lower_priority(pid)` where the system lets us (back to SCHED_OTHER at our own nice value)."""
    try:
        if hasattr(os, "SCHED_IDLE") and os.sched_getscheduler(pid) == os.SCHED_IDLE:
            os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        os.setpriority(os.PRIO_PROCESS, pid, os.getpriority(os.PRIO_PROCESS, 0))
    except OSError:  # gone already, or lowering the nice value back needs a privilege we lack
        pass
