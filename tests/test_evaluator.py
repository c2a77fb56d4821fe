"""The evaluator: config checks, marks, and a real `tscl up --eval-every` run writing eval.csv."""

from __future__ import annotations

import csv
import json
import os
import re
import threading

import msgpack
import numpy as np
import pytest

from common.rl.outcomes import OUTCOMES
from common.wire import fields, messages, topics
from services.evaluator import EvalConfig, last_evaluated
from services.marks import Backlog, MarkGate, lifted, next_mark
from tests.conftest import connect_to_up


def test_marks_are_the_next_multiples():
    assert next_mark(0, 250) == 250 and next_mark(249, 250) == 250 and next_mark(250, 250) == 500
    assert next_mark(1010, 250) == 1250
    # The budget is a mark too where it is not a multiple: the final weights are always evaluated.
    assert next_mark(3000, 500, budget=3100) == 3100 and next_mark(2600, 500, budget=3100) == 3000
    assert next_mark(3120, 500, budget=3100) == 3500 and next_mark(3000, 500, budget=3000) == 3500


class _Sample:
    """What Inbox reads of a zenoh sample: a key, and a payload with len() and to_bytes()."""

    key_expr = "tscl/default/weights"

    def __init__(self, payload: bytes):
        self._bytes = payload
        self.payload = self

    def __len__(self):
        return len(self._bytes)

    def to_bytes(self):
        return self._bytes


def _weights_at(frames) -> bytes:
    return msgpack.packb({"frames": frames, "version": 1})


def test_every_mark_keeps_its_own_weights_however_late_the_loop_looks():
    from common.wire.transport import Inbox

    every = 250
    inbox = Inbox(64, 2**20, accept=MarkGate(0, every))
    # Weights every 130 frames arrive while the main loop does not run at all (a starved relay).
    # With only the newest kept, a loop looking again at 1300 after 780 took it for the mark at
    # 1000, and the mark at 1250 was lost.
    arrivals = list(range(0, 3001, 130))
    for f in arrivals:
        inbox(_Sample(_weights_at(f)))
    kept = [msgpack.unpackb(payload)["frames"] for _, payload in inbox.drain()]
    # The first weights at or past each mark, one per mark, none skipped.
    assert kept == [min(f for f in arrivals if f >= m) for m in range(0, arrivals[-1] + 1, every)]
    assert inbox.dropped == 0


def test_the_gate_lets_the_final_weights_through_where_the_budget_is_no_multiple():
    gate = MarkGate(3000, 500, budget=3100)
    assert gate(_weights_at(3060)) and not gate(_weights_at(3080)) and gate(_weights_at(3100))


def test_the_gate_lets_unreadable_payloads_through_and_can_be_reset():
    gate = MarkGate(500, 250)
    assert not gate(_weights_at(499)) and gate(b"\xc1 not msgpack") and gate(_weights_at("x"))
    assert gate(_weights_at(10**12))  # claims a huge frame count: passes, the full decode rejects it
    assert not gate(_weights_at(600))
    gate.reset(500)  # what the evaluator does when that payload fails its decode: no mark is lost to it
    assert gate(_weights_at(600)) and not gate(_weights_at(700)) and gate(_weights_at(750))


def _w(frames: int, version: int = 0) -> messages.Weights:
    return messages.make_weights(version, frames, {}, sync=True)


def test_the_backlog_keeps_one_weights_per_mark_in_order():
    backlog = Backlog(0, 250)
    assert backlog.reaches(0) and backlog.reaches(None)  # unknown frames: decode to see
    backlog.keep(_w(0), b"a")
    assert not backlog.reaches(130) and backlog.reaches(260) and backlog.mark == 250
    backlog.keep(_w(260), b"b")
    backlog.keep(_w(520), b"c")
    assert len(backlog) == 3 and backlog.mark == 750
    with pytest.raises(ValueError, match="do not reach the mark 750"):
        backlog.keep(_w(700), b"x")
    assert backlog.start() == b"a" and backlog.start() is None  # one evaluation at a time
    assert len(backlog) == 3 and backlog.finish().frames == 0
    assert backlog.start() == b"b" and backlog.finish().frames == 260 and len(backlog) == 1
    with pytest.raises(RuntimeError):
        backlog.finish()


def test_the_backlog_is_over_once_the_budget_point_is_evaluated():
    backlog = Backlog(3000, 500, budget=3100)
    backlog.keep(_w(3050), b"a")
    assert not backlog.final and backlog.mark == 3100
    backlog.keep(_w(3120), b"b")
    assert backlog.final and not backlog.reaches(10**9) and not backlog.over  # takes nothing more
    assert backlog.start() == b"a"
    backlog.requeue()  # the evaluation process was restarted: the same weights go first again
    assert backlog.start() == b"a" and backlog.finish().frames == 3050
    assert backlog.start() == b"b" and not backlog.over
    backlog.finish()
    assert backlog.over and backlog.start() is None


def test_a_budget_of_zero_never_ends_the_backlog():
    backlog = Backlog(0, 100)
    for f in (0, 100, 10**12):
        backlog.keep(_w(f), b"")
    assert not backlog.final


def test_evaluations_leave_idle_cpu_past_max_behind_until_one_mark_is_left():
    # On idle CPU: lifted only past max_behind marks waiting.
    assert [lifted(n, False, False, 3) for n in (0, 1, 3, 4)] == [False, False, False, True]
    # Lifted: they stay so until one mark is left (no switching back and forth at the threshold).
    assert [lifted(n, False, True, 3) for n in (4, 3, 2, 1, 0)] == [True, True, True, False, False]
    assert not lifted(10**6, False, False, 0)  # max_behind 0: never, while training runs
    # Training over: the backlog runs lifted and stays so; a last single mark needs no lifting.
    assert lifted(2, True, False, 0) and lifted(1, True, True, 3) and not lifted(1, True, False, 3)


@pytest.mark.parametrize("kwargs, message", [
    ({"subtasks": ("M9S9",)}, "eval.subtasks: 'M9S9' is not a subtask id"),
    ({"max_behind": -1}, "eval.max_behind must be in"),
    ({"subtasks": ()}, "at least one subtask"),
    ({"policies": ("best",)}, "eval.policies must be"),
    ({"episodes": 0}, "eval.episodes must be in"),
    ({"eval_every": 0}, "eval.eval_every must be in"),
    ({"nice": 25}, "eval.nice must be in"),
])
def test_bad_config_names_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EvalConfig(**kwargs)


def test_columns_cover_every_subtask_and_policy():
    from common.rl.outcomes import flat_names

    cols = EvalConfig(subtasks=("M1S1", "M3S3"), policies=("greedy",)).columns()
    assert cols[:3] == ("frames", "version", "time")
    assert "eval/M1S1/success_greedy" in cols and "eval/M3S3/return_greedy" in cols
    assert not any("sampled" in c for c in cols) and len(cols) == 3 + 2 * (3 + len(flat_names()))


def test_columns_hold_every_outcome_count_after_the_old_ones():
    from common.rl.outcomes import flat_names

    cols = EvalConfig(subtasks=("M3S3",)).columns()
    # The columns of folders written before outcome counts come first, in their old order.
    assert cols[:9] == ("frames", "version", "time", *(f"eval/M3S3/{m}_{p}" for p in ("greedy", "sampled")
                                                       for m in ("success", "return", "length")))
    assert cols[9:] == tuple(f"eval/M3S3/{n}_{p}" for p in ("greedy", "sampled") for n in flat_names())
    assert "eval/M3S3/room_word/needed/wrong_appliance_sampled" in cols and "eval/M3S3/all/failure_greedy" in cols
    # All of them fit one metrics message, on every subtask: map entries and name lengths.
    every = EvalConfig(subtasks=("M1S1", "M2S1", "M3S1", "M1S2", "M2S2", "M3S2", "M1S3", "M2S3", "M3S3")).columns()[3:]
    assert len(every) <= fields.MAX_MAP_ENTRIES and max(map(len, every)) <= fields.MAX_NAME


def test_an_evaluation_records_its_outcome_counts_beside_an_older_folders_rows(tmp_path):
    import logging

    from common.rl.model import ACModel, parameters_to_arrays
    from common.rl.outcomes import FACETS, OUTCOMES
    from common.runtime.checkpoint import DiskFaults
    from common.runtime.runlog import RunLog
    from lab.analysis.suite_data import read_eval
    from services.evaluator import eval_row, evaluate_weights, flat_row, metrics_of

    cfg = EvalConfig(subtasks=("M1S1", "M3S3"), episodes=6, run_dir=str(tmp_path), tensorboard=False)
    # A folder evaluated before outcome counts: its CSV has the old columns only, its JSONL rows no "outcomes".
    old_cols = cfg.columns()[:3 + 12]
    old = {"frames": 0, "version": 0, "time": 1.0, **{c: 0.5 for c in old_cols[3:]}}
    (tmp_path / "eval.jsonl").write_text(json.dumps(old) + "\n")
    (tmp_path / "eval.csv").write_text(",".join(old_cols) + "\n" + ",".join(str(old[c]) for c in old_cols) + "\n")
    assert last_evaluated(tmp_path) == 0  # what --resume reads

    params = parameters_to_arrays(ACModel(cfg.model))
    w = messages.decode(messages.encode(messages.make_weights(4, 1000, params, sync=True)), messages.Weights)
    values, counts = evaluate_weights(cfg, w)
    row = eval_row(w, values, counts)
    runlog = RunLog(tmp_path, "eval", cfg.columns(), DiskFaults(logging.getLogger("test")), tensorboard=False,
                    flatten=flat_row)
    runlog.write(w.frames, row)
    runlog.close()

    # The JSONL keeps the old row as it was, and the new one structured.
    lines = [json.loads(line) for line in (tmp_path / "eval.jsonl").read_text().splitlines()]
    assert lines[0] == old and lines[1]["outcomes"] == counts == row["outcomes"]
    for s in cfg.subtasks:
        for p in cfg.policies:
            c = counts[s][p]
            assert c["episodes"] == 6 and sum(c["all"].values()) == 6 and c["all"]["failure"] == 0
            assert c["all"]["success"] == round(values[f"eval/{s}/success_{p}"] * 6)
            assert set(c) == {"episodes", "all", *FACETS}
    assert sum(counts["M1S1"]["greedy"]["rooms"]["1"].values()) == 6  # one room, fetch only
    assert sum(counts["M1S1"]["sampled"]["kind"]["switch"].values()) == 0
    # The CSV is written again under the new columns: the old row with its figures and empty counts.
    with (tmp_path / "eval.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == cfg.columns()
        rows = list(reader)
    assert [r["frames"] for r in rows] == ["0", "1000"]
    assert rows[0]["eval/M3S3/success_greedy"] == "0.5" and rows[0]["eval/M3S3/all/timeout_greedy"] == ""
    flat = flat_row(row)
    for s in cfg.subtasks:
        for p in cfg.policies:
            for o in OUTCOMES:
                assert int(rows[1][f"eval/{s}/all/{o}_{p}"]) == counts[s][p]["all"][o] == flat[f"eval/{s}/all/{o}_{p}"]
            fetch_timeouts = counts[s][p]["kind"]["fetch"]["timeout"]
            assert int(rows[1][f"eval/{s}/kind/fetch/timeout_{p}"]) == fetch_timeouts
    # The suites' reader takes both rows (an empty count is NaN), and the message carries every value.
    arrays = read_eval(tmp_path)
    assert np.isnan(arrays["eval/M3S3/all/success_sampled"][0]) and arrays["eval/M3S3/all/success_sampled"][1] >= 0
    sent = messages.decode(messages.encode(metrics_of(row)), messages.Metrics)
    assert sent.frames == 1000 and set(sent.values) == set(cfg.columns()[3:])
    assert all(sent.values[k] == float(rows[1][k]) for k in sent.values)


def test_last_evaluated_reads_the_last_complete_row(tmp_path):
    assert last_evaluated(tmp_path) is None
    # The JSONL is the source of truth: its last row may be one the CSV missed, and a torn line is no row.
    (tmp_path / "eval.csv").write_text("frames,version\n0,0\n")
    (tmp_path / "eval.jsonl").write_text('{"frames": 0, "version": 0}\n{"frames": 1040, "version": 13}\n{"fram')
    assert last_evaluated(tmp_path) == 1040


@pytest.mark.integration
@pytest.mark.timeout(360)
def test_up_with_an_evaluator_writes_rows_keyed_by_frames(procs, endpoint, tmp_path):
    # A budget that is no multiple of the interval: its last point is an evaluation too (it
    # used to be missed, and `tscl up` waited 10 minutes for it).
    run_dir, budget, every = tmp_path / "run", 3100, 500
    up = procs.start("up", "--listen", endpoint, "--run-dir", str(run_dir), "--workers", "1", "--envs-per-worker", "4",
                     "--frames", str(budget), "--subtask", "M1S1", "--eval-every", str(every), "--eval-episodes", "3",
                     "--no-progress", name="up")
    seen: list[messages.Metrics] = []
    lock = threading.Lock()
    session = connect_to_up(endpoint, up, procs)
    try:

        def on_eval(sample):
            with lock:
                seen.append(messages.decode(sample.payload.to_bytes(), messages.Metrics))

        session.declare_subscriber(topics.metrics("default", "eval"), on_eval)
        assert up.wait(200) == 0, procs.log(up)
    finally:
        if session is not None:
            session.close()

    with (run_dir / "eval.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    frames = [int(r["frames"]) for r in rows]
    # Frame 0 (the initial weights), then the first weights at or past each multiple of 500, and the budget.
    assert frames[0] == 0 and frames == sorted(set(frames)) and frames[-1] >= budget, frames
    assert frames[-2] < budget, frames
    for k in range(1, budget // every + 1):
        assert any(k * every <= f < (k + 1) * every for f in frames), (k, frames)
    for r in rows:
        for p in ("greedy", "sampled"):
            assert 0.0 <= float(r[f"eval/M3S3/success_{p}"]) <= 1.0
            assert float(r[f"eval/M3S3/length_{p}"]) >= 1
    jsonl = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
    assert [j["frames"] for j in jsonl] == frames
    for j, r in zip(jsonl, rows):  # the counts structured in the JSONL, flat in the CSV
        for p in ("greedy", "sampled"):
            counts = j["outcomes"]["M3S3"][p]
            assert counts["episodes"] == 3 and sum(counts["kind"]["fetch"].values()) + sum(counts["kind"]["switch"].values()) == 3
            assert all(int(r[f"eval/M3S3/all/{o}_{p}"]) == counts["all"][o] for o in OUTCOMES)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["eval"]["eval_every"] == every and config["eval"]["subtasks"] == ["M3S3"]
    # Published too: source eval, the same frames, the namespaced values.
    with lock:
        assert seen and all(m.source == "eval" for m in seen)
        assert {m.frames for m in seen} <= set(frames)
        assert set(seen[0].values) == set(EvalConfig(subtasks=("M3S3",)).columns()[3:])
        by_frames = {int(r["frames"]): r for r in rows}
        for m in seen:  # the CSV's row, outcome counts and all; every episode counted
            assert all(v == float(by_frames[m.frames][k]) for k, v in m.values.items())
            assert sum(m.values[f"eval/M3S3/all/{o}_sampled"] for o in OUTCOMES) == 3
    log = (run_dir / "logs" / "evaluator.log").read_text()
    # Each evaluation's CPU time is logged, and their sum when the evaluator stops.
    per_eval = [float(x) for x in re.findall(r"in [\d.]+ s \(([\d.]+) CPU-s\)", log)]
    total = re.findall(r"evaluator stopped after (\d+) evaluations, ([\d.]+) CPU-s of episodes", log)
    assert per_eval and all(x > 0 for x in per_eval) and len(total) == 1, log[-2000:]
    assert int(total[0][0]) == len(per_eval) and float(total[0][1]) == pytest.approx(sum(per_eval), abs=0.1 * len(per_eval))

    # Resumed at its budget: nothing to train or evaluate, at once (it used to wait 10 minutes
    # for a mark past the budget), and what the run wrote stays as it was (summary.json was zeroed).
    kept = {name: (run_dir / name).read_bytes() for name in ("eval.csv", "eval.jsonl", "summary.json")}
    assert json.loads(kept["summary.json"])["frames"] >= budget
    again = procs.start("up", "--listen", endpoint, "--run-dir", str(run_dir), "--workers", "1", "--envs-per-worker", "4",
                        "--frames", str(budget), "--subtask", "M1S1", "--eval-every", str(every), "--eval-episodes", "3",
                        "--no-progress", "--resume", name="up-resumed")
    assert again.wait(120) == 0, procs.log(again)
    assert {name: (run_dir / name).read_bytes() for name in kept} == kept
    assert "nothing left to evaluate" in (run_dir / "logs" / "evaluator.log").read_text()


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux only")
def test_evaluations_that_fall_behind_leave_idle_cpu_and_every_mark_is_kept(procs, endpoint, tmp_path):
    # Marks every 200 frames of a 1 x 4-env run: they come faster than 3 + 3 M3S3 episodes each are
    # evaluated, so more than one waits at once and the evaluations are lifted while training runs.
    run_dir, budget, every = tmp_path / "run", 3000, 200
    config = tmp_path / "up.toml"
    config.write_text("[eval]\nmax_behind = 1\n")
    up = procs.start("up", "--config", str(config), "--listen", endpoint, "--run-dir", str(run_dir), "--workers", "1",
                     "--envs-per-worker", "4", "--frames", str(budget), "--subtask", "M1S1", "--eval-every", str(every),
                     "--eval-episodes", "3", "--no-progress", name="up")
    assert up.wait(200) == 0, procs.log(up)
    log = (run_dir / "logs" / "evaluator.log").read_text()
    assert re.search(r"\d+ evaluations waiting, training leaves them too little idle CPU: no longer under SCHED_IDLE", log), \
        log[-3000:]
    frames = [json.loads(line)["frames"] for line in (run_dir / "eval.jsonl").read_text().splitlines()]
    assert frames[0] == 0 and frames == sorted(set(frames)) and frames[-1] >= budget, frames
    for k in range(1, budget // every):
        assert any(k * every <= f < (k + 1) * every for f in frames), (k, frames)
    assert not list((run_dir / "eval_pending").glob("*.msgpack"))  # every mark set aside was evaluated


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux only")
def test_where_the_system_refuses_to_lift_in_place_a_new_process_takes_the_cut_evaluation_first():
    from services import evaluator

    cfg = EvalConfig(subtasks=("M1S1",), episodes=1)
    backlog = Backlog(0, 100)
    for f in (0, 100, 200):
        backlog.keep(_w(f), f"{f}".encode())
    started = [evaluator._EvalProcess(cfg, lowered=True)]
    try:
        child = started[0]
        assert child.priority == "SCHED_IDLE" and not child.lifted
        assert backlog.start() == b"0"
        child.lift = lambda: False  # as for a process without the privilege to leave SCHED_IDLE
        started.append(evaluator._reprioritised(child, cfg, backlog))
        new = started[-1]
        assert new is not child and new.lifted and not child.proc.is_alive()
        assert os.sched_getscheduler(new.proc.pid) == os.sched_getscheduler(0)
        assert backlog.busy is None and backlog.start() == b"0"  # the cut one goes first again
        assert evaluator._reprioritised(new, cfg, backlog) is new and not new.lifted  # lowered in place
        assert os.sched_getscheduler(new.proc.pid) == os.SCHED_IDLE
    finally:
        for proc in started:
            proc.close(now=True)


def test_up_config_names_a_bad_eval_interval_or_episode_count():
    from services.up import UpConfig

    with pytest.raises(ValueError, match="up.eval_every must be >= 0"):
        UpConfig(eval_every=-1)
    with pytest.raises(ValueError, match="up.eval_episodes must be >= 1, got 0"):
        UpConfig(eval_episodes=0)


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux only")
def test_a_lowered_process_can_be_given_back_its_priority():
    import subprocess
    import sys

    from common.runtime.lifecycle import lower_priority, restore_priority

    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert lower_priority(child.pid) == "SCHED_IDLE" and os.sched_getscheduler(child.pid) == os.SCHED_IDLE
        restore_priority(child.pid)
        assert os.sched_getscheduler(child.pid) == os.SCHED_OTHER
        assert os.getpriority(os.PRIO_PROCESS, child.pid) == os.getpriority(os.PRIO_PROCESS, 0)
    finally:
        child.kill()
        child.wait()
    restore_priority(child.pid)  # a process gone already is no error


def test_a_service_process_keeps_large_freed_buffers_where_glibc_is():
    import platform
    import subprocess
    import sys
    from pathlib import Path

    code = "from common.runtime.lifecycle import keep_large_buffers; print(keep_large_buffers())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(platform.libc_ver()[0] == "glibc")
