"""A setting of a resumable sweep that names a curriculum: the teacher drives the subtasks while
the evaluator measures the sweep's task throughout, across a cut and a resume from what a clone
has (the decisions' gzipped copy); real processes."""

from __future__ import annotations

import gzip
import json
import time

import pytest

from common.runtime import run_folder
from lab.campaign import run_state
from lab.sweep import resumable, runner
from lab.sweep.results import done_runs

# Trajectory A at 1,000 frames a subtask on a budget of 8,000: the target, M3S3, from 4,000 on.
SWEEP = ("[sweep]\nresumable = true\ntasks = ['M3S3:1.0']\nseeds = 1\neval_every = 2000\nepisodes = 4\n"
         "max_frames = 8000\n[base.up]\nworkers = 1\nenvs_per_worker = 4\n[base.eval]\nidle = false\n"
         "[settings.traj.curriculum]\nname = 'manual'\ntrajectory = 'A'\npacing = 1000\n")
TRAJECTORY_A = ["M1S1", "M2S1", "M3S1", "M3S2", "M3S3"]
RUN = "traj-M3S3-s0"


@pytest.mark.integration
@pytest.mark.timeout(420)
def test_a_settings_curriculum_trains_its_trajectory_across_a_cut_while_the_task_is_evaluated(tmp_path):
    path, out = tmp_path / "s.toml", tmp_path / "out"
    path.write_text(SWEEP)
    run_dir = out / "runs" / RUN

    def clock():  # the time box ends once the run has reached the trajectory's second subtask
        return time.monotonic() + (1e6 if run_state.frames_so_far(run_dir) >= 1500 else 0.0)

    assert runner.run(path, out, within=1.0, clock=clock, log=lambda _: None) == 1
    [cut] = resumable.read_state(run_dir)["attempts"]
    assert cut["ended"] == "time box" and cut["frames"][1] < 8000
    # A clone has the gzipped copy of the decisions, not the log (.gitignore); the teacher resumes from it.
    log_path, copy = run_dir / run_folder.TEACHER_DECISIONS, run_dir / f"{run_folder.TEACHER_DECISIONS}.gz"
    assert gzip.decompress(copy.read_bytes()) == log_path.read_bytes()
    log_path.unlink()
    lines = []
    assert runner.run(path, out, within=1.0, log=lines.append) == 0, lines
    assert any("decisions restored" in line for line in lines), lines
    [record] = done_runs(out)
    assert record["ended"] == "max_frames" and [a["ended"] for a in record["attempts"]] == ["time box", "max_frames"]
    assert not log_path.exists()  # the finished run keeps only the copy
    decisions = [json.loads(line) for line in gzip.decompress(copy.read_bytes()).decode().splitlines()]
    # Every decision is trajectory A's subtask at its frames, before and after the resume: the
    # teacher went on from the learner's frames, not from the trajectory's start.
    assert decisions and all(d["subtask"] == TRAJECTORY_A[min(d["frames"] // 1000, 4)] for d in decisions), decisions
    resumed = [d for d in decisions if d["frames"] >= cut["frames"][1]]
    assert resumed and {d["subtask"] for d in decisions} >= {"M1S1", "M3S3"}
    report = (out / "teachers.md").read_text()  # the sweep's report of what the run trained on
    assert all(f"| {RUN} | {s} |" in report for s in TRAJECTORY_A), report
    # The evaluator measured the sweep's task, not the subtask being trained, at every point.
    points = [r["frames"] for r in record["curve"]]
    assert points[0] == 0 and points[-1] >= 8000 and points == sorted(set(points))
    assert all("eval/M3S3/success_sampled" in r and "eval/M1S1/success_sampled" not in r for r in record["curve"])
