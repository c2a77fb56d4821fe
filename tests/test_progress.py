"""tscl progress on synthetic run folders: runs finished, shared runs counted once, frames to go, throughput."""

from __future__ import annotations

import json
import os
import time

import pytest
from typer.testing import CliRunner

from cli import app
from lab.campaign import progress, suites

SCALE = 0.01  # 50K frames a run


def finish(run, budget, final_episodes=500):
    """What a run that trained its budget and was finally evaluated leaves."""
    run.mkdir(parents=True, exist_ok=True)
    (run / "summary.json").write_text(json.dumps({"frames": budget}))
    (run / "eval.jsonl").write_text(json.dumps({"frames": budget + 40}) + "\n")
    (run / "final_eval.json").write_text(json.dumps({"results": {"M3S3": {"greedy": {"episodes": final_episodes}}}}))


def learner_rows(run, rows):
    """learner_metrics.csv and .jsonl with (time, frames) rows, as the learner writes them."""
    run.mkdir(parents=True, exist_ok=True)
    with (run / "learner_metrics.csv").open("w") as f:
        f.write("version,frames,time,charts/fps\n")
        f.writelines(f"{i + 1},{fr},{t},0\n" for i, (t, fr) in enumerate(rows))
        f.write("99,12")  # a row cut by a kill
    (run / "learner_metrics.jsonl").write_text("".join(json.dumps({"frames": fr, "time": t}) + "\n" for t, fr in rows))


def test_runs_shared_by_suites_are_counted_once_and_frames_left_add_up(tmp_path):
    budget = suites.plan("trajectory", scale=SCALE, seeds=1)[0].frames
    finish(tmp_path / "trajectory" / "baseline-s0", budget)
    finish(tmp_path / "trajectory" / "A-s0", budget, final_episodes=100)  # not on the episodes asked for
    learner_rows(tmp_path / "trajectory" / "B-s1", [(1.0, 10_000), (2.0, 20_000)])  # under way
    rows = progress.suite_progress(tmp_path, [("trajectory", 2), ("teacher", 1)], SCALE)
    traj, teacher = rows
    assert (traj.runs, traj.shared, traj.finished, traj.final_evaluated, traj.running) == (8, 0, 2, 1, 1)
    assert traj.frames_total == 8 * budget and traj.frames_done == 2 * budget + 20_000
    # The teacher suite's baseline and manual B of seed 0 are the trajectory suite's: trained there, once.
    assert (teacher.runs, teacher.shared, teacher.finished) == (6, 2, 0)
    assert teacher.frames_total == 4 * budget and teacher.frames_done == 0
    _, teacher = progress.suite_progress(tmp_path, [("trajectory", 2), ("teacher", 1)], SCALE, extra=True)
    assert (teacher.runs, teacher.shared, teacher.frames_total) == (7, 2, 5 * budget)  # and windowMC


def test_throughput_is_frames_over_the_time_some_run_was_training(tmp_path):
    now = time.time()
    one = [(now - 1000 + s, 1000 * s) for s in range(101)]  # 1,000 frames/s for 100 s
    one += [(now - 300 + s, 200_000 + 1000 * s) for s in range(51)]  # after a stop of 10 minutes: 50 s more
    two = [(now - 1000 + s, 500 * s) for s in range(101)]  # beside it, 500 frames/s
    old = [(now - 30 * 3600 + s, 1000 * s) for s in range(101)]  # before the window
    learner_rows(tmp_path / "trajectory" / "A-s0", one)
    learner_rows(tmp_path / "trajectory" / "B-s0", two)
    learner_rows(tmp_path / "trajectory" / "C-s0", old)
    learner_rows(tmp_path / "ordering" / "regular-s0", two)  # a copy of trajectory B-s0: not counted again
    (tmp_path / "ordering" / "regular-s0" / "experiment.json").write_text(json.dumps({"copied_from": "trajectory/B-s0"}))
    rate = progress.throughput(tmp_path, hours=24, now=now)
    assert rate["training_s"] == pytest.approx(150, abs=1e-6)  # the gap and the old run count neither way
    assert rate["frames"] == 100_000 + 50_000 + 50_000
    assert rate["fps"] == pytest.approx(200_000 / 150)
    assert progress.throughput(tmp_path, hours=0.1, now=now)["frames"] == 50_000  # the last 6 minutes only
    # A resumable sweep's finished run (runs/<run>/, its rows gzipped) counts as well.
    import gzip

    learner_rows(tmp_path / "runs" / "a-M1S1-s0", two)
    csv_path = tmp_path / "runs" / "a-M1S1-s0" / "learner_metrics.csv"
    (csv_path.parent / "learner_metrics.csv.gz").write_bytes(gzip.compress(csv_path.read_bytes()))
    csv_path.unlink()
    assert progress.throughput(tmp_path, hours=24, now=now)["frames"] == 200_000 + 50_000


def test_the_rates_of_the_last_finished_runs_are_each_over_its_own_training_time(tmp_path):
    budget = 200_000
    now = time.time()
    runs = {"A-s0": 1000, "B-s0": 2000, "C-s0": 4000, "baseline-s1": 500}  # frames/s, oldest first
    for age, (rid, fps) in enumerate(reversed(runs.items())):
        run = tmp_path / "trajectory" / rid
        rows = [(now - 10_000 + s, fps * s) for s in range(50)]
        rows += [(now - 5_000 + s, fps * (50 + s)) for s in range(budget // fps - 49)]  # resumed after a stop
        learner_rows(run, rows)
        finish(run, budget)
        (run / "experiment.json").write_text(json.dumps({"frames": budget}))
        os.utime(run / "learner_metrics.csv", (now - age, now - age))
    learner_rows(tmp_path / "trajectory" / "C-s1", [(now, 0), (now + 1, 9000)])  # under way: not finished
    (tmp_path / "trajectory" / "C-s1" / "experiment.json").write_text(json.dumps({"frames": budget}))
    copy = tmp_path / "ordering" / "regular-s0"  # a copy: its rows are another run's
    learner_rows(copy, [(now, 0), (now + 1, 9000)])
    finish(copy, budget)
    (copy / "experiment.json").write_text(json.dumps({"frames": budget, "copied_from": "trajectory/B-s0"}))
    os.utime(copy / "learner_metrics.csv", (now + 5, now + 5))
    assert progress.finished_run_rates(tmp_path, last=3) == pytest.approx([500, 4000, 2000])  # the stop does not count
    assert progress.finished_run_rates(tmp_path / "nothing") == []


def test_tscl_progress_prints_runs_frames_and_time_left(tmp_path):
    budget = suites.plan("ordering", scale=SCALE, seeds=1)[0].frames
    finish(tmp_path / "ordering" / "baseline-s0", budget)
    now = time.time()
    learner_rows(tmp_path / "ordering" / "regular-s0", [(now - 100 + s, 100 * s) for s in range(101)])
    result = CliRunner().invoke(app, ["progress", str(tmp_path), "--suite", "ordering=1", "--scale", str(SCALE)])
    assert result.exit_code == 0, result.output
    assert "ordering (1 seed): 1 of 4 runs finished (1 finally evaluated), 1 under way" in result.output
    assert f"{(3 * budget - 10_000) / 1e6:.1f}M to go" in result.output and "100 frames/s" in result.output
    out = json.loads(CliRunner().invoke(app, ["progress", str(tmp_path), "--suite", "ordering=1", "--scale", str(SCALE),
                                              "--json"]).output)
    assert out["frames_left"] == 3 * budget - 10_000
    assert out["hours_left"] == pytest.approx(out["frames_left"] / 100 / 3600)


@pytest.mark.parametrize("args, message", [
    (["--suite", "trajectory"], "suite must be SUITE=SEEDS"),
    (["--suite", "fig4=3"], "suite must be SUITE=SEEDS"),
    (["--suite", "teacher=0"], "suite must be SUITE=SEEDS"),
    (["--suite", "teacher=3", "--hours", "0"], "--hours must be > 0"),
    ([], "give --suite SUITE=SEEDS (repeatable) for tscl experiment's suites, or --sweep FILE"),
    (["--suite", "teacher=3", "--sweep", "s.toml"], "give --suite SUITE=SEEDS"),
])
def test_tscl_progress_bad_input_is_one_line_and_status_2(tmp_path, args, message):
    result = CliRunner().invoke(app, ["progress", str(tmp_path), *args])
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output


def test_tscl_progress_on_a_missing_folder(tmp_path):
    result = CliRunner().invoke(app, ["progress", str(tmp_path / "nothing"), "--suite", "teacher=3"])
    assert result.exit_code == 2 and "no such folder" in result.output


def test_tscl_progress_on_a_sweep_not_started_reports_its_plan(tmp_path):
    result = CliRunner().invoke(app, ["progress", str(tmp_path / "nothing"), "--sweep", "configs/sweeps/student-next2.toml"])
    assert result.exit_code == 0, result.output
    assert "sweep: 0 of 2 runs finished, 0 part-trained" in result.output and "at most 20.0M frames to go" in result.output
    assert not (tmp_path / "nothing").exists()


def test_a_sweeps_hours_left_take_each_run_at_its_own_settings_pace(tmp_path):
    from lab.sweep.config import load_sweep, measure_sha
    from lab.sweep.resumable import RUNS_DIR, STATE, run_id, sweep_progress

    path = tmp_path / "s.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:0.5']\nseeds = 1\nmax_frames = 1_000_000\nresumable = true\n"
                    "[settings.fast.a2c]\nlr = 1e-3\n[settings.slow.a2c]\nlr = 2e-3\n[settings.new.a2c]\nlr = 3e-3\n")
    bench, settings, _, _ = load_sweep(path)
    sha, measure = {s.name: s.sha for s in settings}, measure_sha(bench, "M1S1:0.5")
    out = tmp_path / "out"
    out.mkdir()
    # fast finished at 1,000 frames/s; slow is part-trained at 250 frames/s (two closed attempts, one open).
    (out / "runs.jsonl").write_text(json.dumps({"setting": "fast", "sha": sha["fast"], "measure": measure, "seed": 0,
                                                "task": "M1S1:0.5", "frames": 1_000_000, "seconds": 1000.0}) + "\n")
    slow = out / RUNS_DIR / run_id("slow", "M1S1:0.5", 0)
    slow.mkdir(parents=True)
    (slow / STATE).write_text(json.dumps({"setting": "slow", "sha": sha["slow"], "measure": measure, "attempts": [
        {"seconds": 400.0, "frames": [0, 100_000]}, {"seconds": 400.0, "frames": [100_000, 200_000]},
        {"seconds": None, "frames": [200_000]}]}))
    (slow / "learner_metrics.jsonl").write_text(json.dumps({"frames": 400_000}) + "\n")
    swept = sweep_progress(out, path)
    assert swept["done"] == 1, swept  # runs.jsonl's record is one of the file's runs as it is now
    assert swept["frames_left"] == 600_000 + 1_000_000
    # slow: 600K frames at its own 250 frames/s; new (not run): the slowest known pace, slow's.
    from lab.sweep.results import RUN_OVERHEAD_S

    assert swept["hours_left"] == pytest.approx((2400 + RUN_OVERHEAD_S + 4000 + RUN_OVERHEAD_S) / 3600)


def test_a_part_trained_run_without_its_checkpoint_counts_as_not_started(tmp_path):
    from lab.sweep.config import load_sweep, measure_sha
    from lab.sweep.resumable import RUNS_DIR, STATE, run_id, sweep_progress

    path = tmp_path / "s.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:0.5']\nseeds = 1\nmax_frames = 1_000_000\nresumable = true\n[settings.a.a2c]\nlr = 1e-3\n")
    bench, settings, _, _ = load_sweep(path)
    run = tmp_path / "out" / RUNS_DIR / run_id("a", "M1S1:0.5", 0)
    run.mkdir(parents=True)
    (run / STATE).write_text(json.dumps({"setting": "a", "sha": settings[0].sha, "measure": measure_sha(bench, "M1S1:0.5"),
                                         "attempts": [{"seconds": 400.0, "frames": [0, 300_000]}]}))
    (run / "learner_metrics.csv").write_text("version,frames\n1,300000\n")
    swept = sweep_progress(tmp_path / "out", path)
    assert swept["part_trained"][0]["afresh"] and swept["frames_left"] == 1_000_000
    (run / "checkpoint.pt").write_bytes(b"")
    swept = sweep_progress(tmp_path / "out", path)
    assert not swept["part_trained"][0]["afresh"] and swept["frames_left"] == 700_000
