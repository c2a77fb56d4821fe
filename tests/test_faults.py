"""Faults survived with real processes over zenoh on loopback (issue 5)."""

from __future__ import annotations

import json
import re
import signal
import time

import pytest
import torch

from tests.conftest import wait_for
from tests.test_distributed import last_frames, metrics, start_system

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]


def test_learner_sigkill_and_resume_never_goes_backwards(procs, endpoint, tmp_path):
    run_dir = tmp_path / "run"
    learner, workers = start_system(procs, endpoint, run_dir, mode="sync")
    for _ in range(3):  # kill it at different points, some of them surely mid-save
        wait_for(lambda: last_frames(run_dir) >= 1500, 90, what="training")
        time.sleep(1.3)
        procs.stop(learner, signal.SIGKILL)
        torch.load(run_dir / "checkpoint.pt", weights_only=True)  # never half-written
        learner = procs.start("learner", "--connect", endpoint, "--run", "t", "--run-dir", str(run_dir),
                              "--mode", "sync", "--resume", name="learner")
        before = last_frames(run_dir)
        wait_for(lambda: last_frames(run_dir) > before + 800, 90, what="training after the restart")
    rows = metrics(run_dir)
    versions = [r["version"] for r in rows]
    assert versions == sorted(set(versions)), "a version repeated or went backwards"
    frames = [r["frames"] for r in rows]
    assert frames == sorted(frames)
    assert all(w.poll() is None for w in workers), "workers must ride out the learner's restarts"


@pytest.mark.parametrize("credits", [0, -1])  # the default (the lag cap, 4), and none
def test_stalled_learner_does_not_kill_the_run(procs, endpoint, tmp_path, credits):
    run_dir = tmp_path / "run"
    config = tmp_path / "learner.toml"
    config.write_text(f"[learner]\ncredits = {credits}\n")
    learner, workers = start_system(procs, endpoint, run_dir, mode="async", extra=("--config", str(config)))
    wait_for(lambda: last_frames(run_dir) >= 1000, 90, what="training")
    import os

    os.kill(learner.pid, signal.SIGSTOP)
    time.sleep(7)  # longer than zenoh's 5 s blocking limit
    os.kill(learner.pid, signal.SIGCONT)
    resumed = last_frames(run_dir)
    wait_for(lambda: last_frames(run_dir) > resumed + 2000, 90, what="training after SIGCONT")
    assert learner.poll() is None and all(w.poll() is None for w in workers)
    last = metrics(run_dir)[-1]
    if credits == -1:  # what piled up while it was stopped is dropped as too old or from the inbox, and counted
        assert last["counts/dropped_stale"] + last["counts/dropped_inbox"] > 0
    else:  # the workers waited for credits: no more than the 4 granted were in flight, and the inbox never filled
        assert last["counts/dropped_inbox"] == 0 and last["counts/dropped_stale"] <= 4


def test_up_restarts_a_crashed_worker(procs, endpoint, tmp_path):
    run_dir = tmp_path / "up"
    up = procs.start("up", "--listen", endpoint, "--run", "u", "--run-dir", str(run_dir), "--workers", "2",
                     "--envs-per-worker", "4", "--frames", "12000", "--no-progress", name="up")
    log0 = run_dir / "logs" / "w0.log"
    pid = int(wait_for(lambda: log0.exists() and re.search(r"pid (\d+)", log0.read_text()), 60, what="w0 up").group(1))
    wait_for(lambda: last_frames(run_dir) > 500, 60, what="training")
    import os

    os.kill(pid, signal.SIGKILL)
    wait_for(lambda: len(re.findall(r"pid (\d+)", log0.read_text())) >= 2, 60, what="w0 restarted")
    assert up.wait(180) == 0, procs.log(up)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["restarts"] == 1
    assert "w0 exited with -9; restart 1" in procs.log(up)


HANGS_ON_STOP = """
import sys, threading
from common.runtime.lifecycle import setup_process

stop = setup_process("hangs", stop_within=float(sys.argv[1]))
print("ready", flush=True)
stop.wait()
if sys.argv[2] == "hang":
    threading.Event().wait()  # a stop that never ends, as a call blocked on a dead peer
"""


@pytest.mark.parametrize("how", ["hang", "stop"])
def test_a_service_whose_stop_hangs_exits_anyway_and_says_where(how):
    import subprocess
    import sys

    from tests.conftest import ROOT

    p = subprocess.Popen([sys.executable, "-c", HANGS_ON_STOP, "2", how], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline() == "ready\n"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert "hangs: SIGTERM received, stopping" in err
    if how == "hang":  # the stack of every thread, then status 1
        assert p.returncode == 1 and "Timeout (0:00:02)!" in err and 'line 9 in <module>' in err, err
    else:
        assert p.returncode == 0 and "Timeout" not in err, err
