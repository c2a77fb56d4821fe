"""A resumable sweep's runs (`[sweep] resumable = true`): each in its own folder, cut and resumed.

Each (setting, task, seed) trains in `<out>/runs/<setting>-<subtask>-s<seed>/` by `tscl up`
(`up.toml` there: the setting's tables, [up] with the run's budget, seed, subtask and the
evaluator's `eval_every` and `eval_episodes`, [eval] with the run's subtask and both policies),
the product's evaluator writing `eval.jsonl`/`eval.csv` beside the learner's rows. The sweep
sends it SIGTERM (the learner checkpoints) once the sampled policy's success at an evaluation
point reaches `stop_at`, or when the time box (`--within`) is over; it ends by itself at
`max_frames`. The next command resumes a cut run with `tscl up --resume` (the learner and the
evaluator continue their files), or starts it afresh where no checkpoint was left (what the
earlier attempt left is removed, as `tscl experiment` does).

Every attempt is kept in the run's `sweep_run.json`: its start (epoch seconds), wall seconds
(start-up and stop included), learner frames at its start and end, CPU seconds of the `tscl up`
process tree (`os.wait4`), the 1-minute load before and after, `lab.bench.machine_probe`'s figures
before it, the commit, and how it ended. An attempt whose sweep command was killed is closed by
the next command from the run's files (its end: the checkpoint written as it stopped, or the
learner's last row) and has no CPU seconds. A finished run's record in runs.jsonl sums the
attempts; the seconds at an evaluation point are the seconds of the attempts before the one
that trained its weights plus, in that one, the time from its start to the learner row of those
weights (learner_metrics.csv), so the evaluator's lag never counts. Its folder then keeps what
recomputes every figure (eval.jsonl, eval.csv, config.json, summary.json, sweep_run.json, and
gzipped learner_metrics.csv, up.log, logs/ and, with a teacher, teacher_decisions.jsonl) and its last
checkpoint. A part-trained run's folder is committed with its checkpoint, learner_metrics.csv,
eval_pending/ and a gzipped copy of the teacher's decisions, which the next attempt writes back
where the log itself is missing (.gitignore): the same command resumes it on a fresh clone, on
another machine.
"""

from __future__ import annotations

import bisect
import json
import os
import signal
import time
from pathlib import Path

from common.runtime import run_folder
from lab.bench.time_to_skill import parse_task
from lab.campaign import run_state
from lab.sweep.config import SweepConfig, load_sweep, measure_sha
from lab.sweep.results import (PART, RUNS_DIR, RUNS_NAME, commit, current_runs, done_runs, eval_rows, expected_seconds, run_id,
                               write_results)

STATE = "sweep_run.json"
"""The run's attempts and what it is (setting, its sha, the measure's sha, task, seed)."""
MIN_ATTEMPT_S = 120.0
"""An attempt starts only with this much left in the time box: start-up and the stop take about half of it."""
STOP_WAIT_S = 120.0
"""Longest wait for a `tscl up` to checkpoint and exit after SIGTERM before it is killed."""
STATUS_EVERY_S = 60.0
"""Seconds between status lines of the run that trains."""
POLICIES = ("greedy", "sampled")


def success(row: dict, subtask: str, policy: str = "sampled") -> float | None:
    return row.get(f"eval/{subtask}/success_{policy}")


def latest_text(rows: list[dict], subtask: str) -> str:
    """'at 200,000 frames: greedy 12%, sampled 30%' of the last evaluation ('no evaluation yet')."""
    if not rows:
        return "no evaluation yet"
    last = rows[-1]
    return f"at {last['frames']:,} frames: " + ", ".join(
        f"{p} {success(last, subtask, p):.0%}" for p in POLICIES if success(last, subtask, p) is not None)


def finished(run_dir: Path, bench: SweepConfig, task: str) -> str | None:
    """How a run ended ("stop_at", "max_frames") if it did, else None."""
    subtask = parse_task(task)[0]
    if any((success(r, subtask) or 0.0) >= bench.stop_for(task) for r in eval_rows(run_dir)):
        return "stop_at"
    return "max_frames" if run_state.finished(run_dir, bench.max_frames) else None


def up_tables(setting_tables: dict, bench: SweepConfig, task: str, seed: int, run_dir: Path) -> dict:
    """The run's `tscl up` config: the setting's tables, the run's [up] and the evaluator's [eval] over them."""
    from common.wire.transport import free_endpoint

    subtask = parse_task(task)[0]
    up = {**setting_tables.get("up", {}), "run": "sweep", "run_dir": str(run_dir), "listen": free_endpoint(),
          "frames": bench.max_frames, "subtask": subtask, "seed": seed, "eval_every": bench.eval_every,
          "eval_episodes": bench.episodes, "progress": False}
    return {**setting_tables, "up": up, "eval": {**setting_tables.get("eval", {}), "subtasks": [subtask],
                                                "policies": list(POLICIES)}}


def read_state(run_dir: Path) -> dict | None:
    try:
        return json.loads((run_dir / STATE).read_text())
    except (OSError, ValueError):
        return None


def write_state(run_dir: Path, state: dict) -> None:
    from common.runtime.checkpoint import write_atomic

    write_atomic(run_dir / STATE, json.dumps(state, indent=1).encode(), sync=False)


def open_run(run_dir: Path, what: dict, log) -> dict:
    """The run's state, with an attempt its killed sweep left open closed from the files. A folder of
    another run under the same name (the setting or the measure changed since) is moved aside."""
    state = read_state(run_dir)
    if state is not None and {k: state.get(k) for k in what} != what:
        aside = run_dir.with_name(f"{run_dir.name}.{state.get('sha')}-{state.get('measure')}")
        run_dir.rename(aside)
        log(f"{run_dir} held a run of another setting or measure: moved to {aside}")
        state = None
    if state is None:
        return {**what, "attempts": []}
    last = state["attempts"][-1] if state["attempts"] else None
    if last is not None and last["seconds"] is None:
        ends = [(run_dir / run_folder.CHECKPOINT).stat().st_mtime] if (run_dir / run_folder.CHECKPOINT).exists() else []
        row = _last_learner_row(run_dir)
        ends += [row["time"]] if row else []
        last.update(seconds=max([last["start"], *ends]) - last["start"], ended="the sweep command was killed")
        last["frames"][1] = run_state.frames_so_far(run_dir)
        write_state(run_dir, state)
    return state


def continue_run(run_dir: Path, what: dict, tables: dict, bench: SweepConfig, log) -> bool:
    """Copy into `run_dir` (not started) the finished run of the same name in `bench.continue_from`, if
    it is the same setting (`tables`), task and seed measured the same way on a smaller budget and
    ended at that budget: its files (logs unpacked, to be appended to), attempts and checkpoint, under
    this sweep's measure. True if it did; the caller's attempt then resumes it to this budget. A
    setting whose schedules decay over the budget is never continued: on another budget it is
    another run."""
    import dataclasses
    import shutil

    from common.runtime.config import load_toml

    source = Path(bench.continue_from) / RUNS_DIR / run_dir.name
    state = read_state(source)
    if state is None or read_state(run_dir) is not None:
        return False
    if any(tables.get(t, {}).get(k, "constant") != "constant" for t in ("a2c", "ppo") for k in ("lr_schedule", "entropy_schedule")):
        log(f"{run_dir.name}: its schedules run over the budget, so {source} is another run: starts afresh")
        return False
    try:
        budget = int(load_toml(source / run_folder.RUN_CONFIG)["up"]["frames"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    earlier = dataclasses.replace(bench, max_frames=budget, continue_from=None)
    same = {k: state.get(k) for k in ("sha", "task", "seed")} == {k: what[k] for k in ("sha", "task", "seed")}
    if not same or budget >= bench.max_frames or state.get("measure") != measure_sha(earlier, what["task"]):
        log(f"{run_dir.name}: {source} is not this run on a smaller budget (another setting or measure): starts afresh")
        return False
    if finished(source, earlier, what["task"]) != "max_frames":
        log(f"{run_dir.name}: {source} did not end at its budget ({budget:,} frames): starts afresh")
        return False
    if run_dir.exists():
        shutil.rmtree(run_dir)  # what an attempt without a state left: nothing of this run
    shutil.copytree(source, run_dir)
    run_state.unpack_logs(run_dir)
    write_state(run_dir, {**state, **what, "continued_from": {"dir": str(source), "measure": state["measure"], "frames": budget}})
    log(f"{run_dir.name}: continues {source} from its {budget:,} frames")
    return True


def _last_learner_row(run_dir: Path) -> dict | None:
    from common.runtime.runlog import last_row

    return last_row(run_dir, run_folder.LEARNER_METRICS)


def wait_free(run_dir: Path, timeout: float = STOP_WAIT_S) -> str | None:
    """Wait for a `tscl up` that still holds the folder (a killed sweep's, checkpointing as it stops);
    the error text if it still holds it after `timeout`."""
    from common.runtime.folder_lock import held_by_another

    deadline = time.monotonic() + timeout
    while (busy := held_by_another(run_dir)) and time.monotonic() < deadline:
        time.sleep(1.0)
    return busy


def attempt(run_dir: Path, tables: dict, state: dict, bench: SweepConfig, task: str, deadline, clock, log) -> str:
    """Train the run once, until it ends, reaches stop_at, or the time box (`clock() >= deadline`)
    is over; returns how the attempt ended ("stop_at", "max_frames", "time box", or a failure's text)."""
    from common.runtime.checkpoint import write_atomic
    from common.runtime.config import dump_toml
    from lab.bench.machine_probe import probe

    subtask, resume = parse_task(task)[0], (run_dir / run_folder.CHECKPOINT).exists()
    if not resume and run_dir.exists() and run_state.clear_attempt(run_dir):
        log(f"{run_dir.name} starts afresh: removed what an attempt without a checkpoint left")
        state["attempts"] = []  # their training is gone with them
    if resume and run_state.restore_log(run_dir, run_folder.TEACHER_DECISIONS):
        log(f"{run_dir.name}: the teacher's decisions restored from their committed copy")
    run_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(run_dir / run_folder.RUN_CONFIG, dump_toml(tables).encode())
    load, speed = os.getloadavg()[0], probe()  # whether the run had the machine, and how fast it was
    frames0 = run_state.frames_so_far(run_dir) if resume else 0
    now = {"start": time.time(), "seconds": None, "frames": [frames0, None], "cpu_s": None, "load_1min": [round(load, 2), None],
           "probe": speed, "commit": commit(), "resumed": resume, "ended": None}
    state["attempts"].append(now)
    write_state(run_dir, state)
    proc = run_state.start_tscl(["up", "--config", str(run_dir / run_folder.RUN_CONFIG), "--resume" if resume else "--no-resume"],
                                run_dir / run_folder.UP_LOG)
    log(f"{run_dir.name}: {'resumed at ' + format(frames0, ',') + ' frames' if resume else 'started'} (pid {proc.pid})")
    ended, rusage, stopping, status_at = None, None, None, time.monotonic()
    try:
        while rusage is None:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                rusage, proc.returncode = ru, os.waitstatus_to_exitcode(status)
                break
            if stopping is None:
                if finished(run_dir, bench, task) == "stop_at":
                    ended = "stop_at"
                elif deadline is not None and clock() >= deadline:
                    ended = "time box"
                if ended is not None:
                    proc.send_signal(signal.SIGTERM)  # tscl up stops its children; the learner checkpoints
                    stopping = time.monotonic()
            elif time.monotonic() - stopping > STOP_WAIT_S:
                log(f"{run_dir.name}: tscl up did not stop in {STOP_WAIT_S:.0f} s: killing it")
                proc.kill()
            if time.monotonic() - status_at >= STATUS_EVERY_S:
                status_at = time.monotonic()
                log(f"{run_dir.name}: {run_state.frames_so_far(run_dir):,} of {bench.max_frames:,} frames; "
                    f"{latest_text(eval_rows(run_dir), subtask)}")
            time.sleep(0.5)
    finally:
        if rusage is None:  # this command is stopping (SIGTERM, Ctrl-C): its run checkpoints too
            ended = "the sweep command was stopped"
            proc.send_signal(signal.SIGTERM)
            rusage = _reap(proc, STOP_WAIT_S)
        ended = finished(run_dir, bench, task) or ended or f"tscl up exited with {proc.returncode} before the end"
        # The teacher's journal resumes only with its whole log: a gzipped copy is what a clone has of it.
        run_state.compress_logs(run_dir, (run_folder.TEACHER_DECISIONS,), keep=True)
        now.update(seconds=time.time() - now["start"], ended=ended,
                   cpu_s=None if rusage is None else rusage.ru_utime + rusage.ru_stime)
        now["frames"][1] = run_state.frames_so_far(run_dir)
        now["load_1min"][1] = round(os.getloadavg()[0], 2)
        write_state(run_dir, state)
    return ended


def _reap(proc, timeout: float):
    """Wait for `proc` to exit (killed after `timeout`); its rusage, the process tree's it waited for."""
    deadline = time.monotonic() + timeout
    while True:
        late = time.monotonic() >= deadline
        if late:
            proc.kill()
        pid, status, ru = os.wait4(proc.pid, 0 if late else os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return ru
        time.sleep(0.2)


def seconds_at(learner_rows: list[tuple[float, int]], attempts: list[dict]):
    """frames -> training seconds when the learner had them: the seconds of the attempts before the
    one whose window holds the learner row of those frames, plus that row's time from its start."""
    def at(frames: int) -> float:
        t = next((t for t, f in learner_rows if f >= frames), None) if frames > 0 else None
        if t is None:  # the initial weights (or frames past the learner's last row)
            return 0.0 if frames <= 0 else sum(a["seconds"] for a in attempts)
        offset = 0.0
        for a in attempts:
            if t <= a["start"] + a["seconds"] or a is attempts[-1]:
                return offset + max(0.0, t - a["start"])
            offset += a["seconds"]
        return offset
    return at


def episodes_at(counts: list[tuple[int, int]]):
    """frames -> the learner's training episodes when it had them (counts: learner_episodes' (frames,
    episodes)), from the first row at or past them; None past the last row."""
    def at(frames: int) -> int | None:
        return 0 if frames <= 0 else next((e for f, e in counts if f >= frames), None)
    return at


def missing_points(frames: list[int], every: int) -> list[int]:
    """The marks (multiples of `every` up to the last row's frames, sorted rows) with no evaluation: the
    first row at or past such a mark is a later mark's. The evaluator loses none (it sets weights aside
    until evaluated), so these are rows lost after it wrote them."""
    missing = []
    for mark in range(0, frames[-1] + 1 if frames else 0, every):
        i = bisect.bisect_left(frames, mark)
        if i == len(frames) or frames[i] >= mark + every:
            missing.append(mark)
    return missing


def run_record(run_dir: Path, state: dict, bench: SweepConfig, task: str, seed: int) -> dict:
    """A finished (or, for the curves, part-trained) run as bench learn's record (lab.bench.time_to_skill.record)
    summed over its attempts, with every evaluator row (`curve`, both policies) and the attempts; and, where
    the learner counted them, the training episodes at each evaluation (`train_episodes`, in evals' order)
    and at the first one past each threshold (`reached_episodes`)."""
    subtask, thresholds = parse_task(task)
    attempts = [a for a in state["attempts"] if a["seconds"] is not None]
    learner_csv = run_dir / run_folder.csv(run_folder.LEARNER_METRICS)
    at = seconds_at(run_state.learner_rows(learner_csv, 0.0), attempts)
    rows = eval_rows(run_dir)
    evals = [(r["frames"], round(at(r["frames"]), 2), success(r, subtask)) for r in rows if success(r, subtask) is not None]
    reached = {f"{t:g}": next(((f, s) for f, s, x in evals if x >= t), None) for t in thresholds}
    counts = run_state.learner_episodes(learner_csv)
    episodes = {}
    if counts:
        on = episodes_at(counts)
        episodes = {"train_episodes": [on(f) for f, _, _ in evals],
                    "reached_episodes": {t: None if hit is None else on(hit[0]) for t, hit in reached.items()}}
    frames, seconds = run_state.frames_so_far(run_dir), sum(a["seconds"] for a in attempts)
    measured = [a for a in attempts if a["cpu_s"] is not None]
    cpu_s, cpu_frames = sum(a["cpu_s"] for a in measured), sum(a["frames"][1] - a["frames"][0] for a in measured)
    try:
        algo = json.loads((run_dir / run_folder.CONFIG).read_text())["learner"]["algo"]
    except (OSError, ValueError, KeyError):
        algo = ""
    return {"system": "up", "subtask": subtask, "seed": seed, "thresholds": list(thresholds), "reached": reached,
            "evals": evals, "frames": frames, "seconds": seconds, "cpu_s": cpu_s, "algo": algo,
            "fps": frames / seconds if seconds > 0 else 0.0,
            "cpu_per_kframe": 1000 * cpu_s / cpu_frames if cpu_frames > 0 else 0.0,
            "cpu_unmeasured_attempts": len(attempts) - len(measured), "ended": finished(run_dir, bench, task),
            "run_dir": f"{RUNS_DIR}/{run_dir.name}", "attempts": attempts, "curve": rows,
            "missing_points": missing_points([r["frames"] for r in rows], bench.eval_every), **episodes}


def keep_for_review(run_dir: Path) -> None:
    """Gzip the finished run's learner rows, the teacher's decisions and logs: the folder is committed, its
    figures recomputable."""
    logs = [f"{run_folder.LOGS}/{p.name}" for p in sorted((run_dir / run_folder.LOGS).glob("*.log"))]
    run_state.compress_logs(run_dir, (run_folder.UP_LOG, run_folder.csv(run_folder.LEARNER_METRICS),
                                      run_folder.TEACHER_DECISIONS, *logs))


def run_todo(out: Path, todo: list, bench: SweepConfig, settings: list, changes: dict, rule, pace, log) -> int:
    """Train (or resume) every (seed, task, setting) of `todo` in its run folder, appending each finished
    run to runs.jsonl; returns how many are left or failed. With a time box (`pace`), the run training
    when it is over is stopped and left, part-trained, for the next command."""
    failed = 0
    for i, (seed, task, s) in enumerate(todo):
        left = len(todo) - i
        if pace.deadline is not None and pace.deadline - pace.clock() < MIN_ATTEMPT_S:
            log(f"the time box is over: {left} run{'s' * (left > 1)} left, run the same command again to go on")
            return left + failed
        measure = measure_sha(bench, task)
        run_dir = out / RUNS_DIR / run_id(s.name, task, seed)
        busy = wait_free(run_dir)
        if busy:
            failed += 1
            log(f"not starting {run_dir.name}: {busy}")
            continue
        what = {"setting": s.name, "sha": s.sha, "measure": measure, "task": task, "seed": seed}
        if bench.continue_from is not None:
            continue_run(run_dir, what, s.tables, bench, log)
        state = open_run(run_dir, what, log)
        ended = finished(run_dir, bench, task)
        if ended is None:
            log(f"run {i + 1} of {len(todo)}: {s.name} {task} seed {seed}" + (
                f", part-trained: {run_state.frames_so_far(run_dir):,} frames in {len(state['attempts'])} attempts"
                if state["attempts"] else ""))
            ended = attempt(run_dir, up_tables(s.tables, bench, task, seed, run_dir), state, bench, task, pace.deadline,
                            pace.clock, log)
        if ended in ("stop_at", "max_frames"):
            row = {"setting": s.name, "sha": s.sha, "measure": measure, "changes": changes[s.name],
                   "commit": state["attempts"][-1]["commit"] if state["attempts"] else commit(),
                   **run_record(run_dir, state, bench, task, seed)}
            with open(out / RUNS_NAME, "a") as f:
                f.write(json.dumps(row) + "\n")
            keep_for_review(run_dir)
            log(f"{run_dir.name}: ended at {ended} ({row['frames']:,} frames, {row['seconds']:.0f} s in "
                f"{len(state['attempts'])} attempts); {latest_text(row['curve'], row['subtask'])}; {row['fps']:,.0f} frames/s")
            if row["missing_points"]:
                gap = row["missing_points"]
                log(f"{run_dir.name}: warning: {len(gap)} evaluation points missing ({gap[0]:,} to {gap[-1]:,} frames; "
                    f"the rows were lost after they were written): its curve has a gap (missing_points in {RUNS_NAME})")
        write_results(out, bench, settings, rule, part_trained(out, bench, settings))
        if ended == "time box":
            log(f"{run_dir.name}: stopped by the time box at {run_state.frames_so_far(run_dir):,} frames; {left} "
                f"run{'s' * (left > 1)} left, run the same command again to go on")
            return left + failed
        if ended not in ("stop_at", "max_frames"):
            failed += 1
            log(f"{run_dir.name}: {ended}; resumed by the next command (log: {run_dir / run_folder.UP_LOG})")
    if not todo:
        write_results(out, bench, settings, rule, part_trained(out, bench, settings))
    return failed


def part_trained(out: Path, bench: SweepConfig, settings: list) -> list[dict]:
    """Records of the runs that the file's settings make now, started but not finished, their setting
    named with PART (for the curves only: a part-trained run is no result)."""
    now = {(s.name, s.sha) for s in settings}
    records = []
    for path in sorted((out / RUNS_DIR).glob(f"*/{STATE}")):
        state = read_state(path.parent)
        if (not state or (state.get("setting"), state.get("sha")) not in now
                or state.get("measure") != measure_sha(bench, state["task"]) or finished(path.parent, bench, state["task"])):
            continue
        record = run_record(path.parent, state, bench, state["task"], state["seed"])
        if record["evals"]:
            records.append({**record, "setting": f"{state['setting']} {PART}"})
    return records


def sweep_state(out: Path, bench: SweepConfig, settings: list) -> dict:
    """How far a resumable sweep is: runs planned and done (as the file says now), and each
    part-trained run's frames, attempts, seconds and latest evaluation."""
    planned = [(seed, task, s) for seed in range(bench.seeds) for task in bench.tasks for s in settings]
    done = {(r["setting"], r["sha"], r["measure"], r["seed"]) for r in current_runs(done_runs(out), bench, settings)}
    todo = [(seed, task, s) for seed, task, s in planned if (s.name, s.sha, measure_sha(bench, task), seed) not in done]
    runs, left = [], []
    for seed, task, s in todo:
        run_dir = out / RUNS_DIR / run_id(s.name, task, seed)
        state = read_state(run_dir)
        if state is None or state.get("sha") != s.sha or not state["attempts"]:
            left.append({"sha": s.sha, "measure": measure_sha(bench, task), "frames": 0})
            continue
        closed = [a for a in state["attempts"] if a["seconds"] is not None and a.get("frames")]
        open_now = state["attempts"][-1]["seconds"] is None
        # Without a checkpoint (lost with another machine's disk) the next command trains it afresh.
        afresh = not open_now and not (run_dir / run_folder.CHECKPOINT).exists()
        trained = run_state.frames_so_far(run_dir)
        left.append({"sha": s.sha, "measure": measure_sha(bench, task), "frames": 0 if afresh else trained,
                     "seconds_so_far": sum(a["seconds"] for a in closed),
                     "frames_in_attempts": sum(a["frames"][1] - a["frames"][0] for a in closed)})
        rows = eval_rows(run_dir)
        last = rows[-1] if rows else {}
        subtask = parse_task(task)[0]
        runs.append({"run": run_dir.name, "frames": trained, "max_frames": bench.max_frames,
                     "attempts": len(state["attempts"]), "seconds": sum(a["seconds"] or 0.0 for a in state["attempts"]),
                     "open": open_now, "afresh": afresh, "latest": latest_text(rows, subtask),
                     "latest_frames": last.get("frames"), **{p: success(last, subtask, p) for p in POLICIES}})
    return {"planned": len(planned), "done": len(planned) - len(todo), "part_trained": runs, "left": left}


def sweep_progress(out: Path, path: Path) -> dict:
    """`tscl progress --sweep FILE`: the sweep's runs planned and finished, its part-trained runs
    (sweep_state), the frames left at most (the budgets of the runs not finished, less what the
    part-trained have; a run may stop early, at `stop_at`), and the hours they take at most, each
    run at its own setting's pace (`expected_seconds`: finished runs, else the run's own attempts,
    else the slowest setting's; None before any run)."""
    bench, settings, _, _ = load_sweep(path)
    state = sweep_state(Path(out), bench, settings)
    left = state.pop("left")
    records = done_runs(Path(out)) + [{"sha": r["sha"], "measure": r["measure"], "seconds": r["seconds_so_far"],
                                       "frames": r["frames_in_attempts"]} for r in left if r.get("frames_in_attempts")]
    seconds = [expected_seconds(records, r["measure"], r["sha"], max(0, bench.max_frames - r["frames"])) for r in left]
    hours = None if any(x is None for x in seconds) else sum(seconds) / 3600
    return {**state, "frames_left": max(0, sum(bench.max_frames - r["frames"] for r in left)), "hours_left": hours}
