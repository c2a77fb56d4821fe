"""Chaos soak (issue 12): SIGKILLs at random times across every child of `tscl up`, the whole tree killed
and resumed, and a standalone router restarted under services started separately.

CI runs a bounded size (TSCL_SOAK_KILLS, default 5: each kind of child once). The campaign for the
closing note is the same tests with a larger TSCL_SOAK_KILLS; TSCL_SOAK_FIGURES names a JSON file
that receives the figures (kills by kind, restarts, the seconds each restart took to rejoin).
"""

from __future__ import annotations

import csv
import datetime
import json
import os
import re
import signal
import statistics
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from common.runtime import run_folder
from common.runtime.checkpoint import load_torch
from common.wire import messages, topics
from tests.conftest import connect_to_up, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.slow]

KILLS = int(os.environ.get("TSCL_SOAK_KILLS", "5"))
FIGURES = os.environ.get("TSCL_SOAK_FIGURES")
KINDS = ("learner", "teacher", "evaluator", "w0", "w1")
TRAJECTORY_B = ["M1S1", "M2S1", "M2S2", "M3S2", "M3S3"]
PACING = 2000
FRAMES_PER_KILL = 1500
"""Frame budget per kill: the kills fall at random frames of the first 80% of the run."""


class Wire:
    """What the learner and the teacher published, in arrival order, seen from a client session."""

    def __init__(self, session, run: str):
        self.lock = threading.Lock()
        self.weights: list[tuple[int, int]] = []  # (version, frames)
        self.metrics: list[tuple[int, int]] = []
        self.decisions: list[dict] = []
        session.declare_subscriber(topics.weights(run), self._on(self.weights, messages.Weights))
        session.declare_subscriber(topics.metrics(run, "learner"), self._on(self.metrics, messages.Metrics))
        session.declare_subscriber(topics.decisions(run), self._on_decision)

    def _on(self, into: list, kind):
        def callback(sample):
            m = messages.decode(sample.payload.to_bytes(), kind)  # the services' own output: must decode
            with self.lock:
                into.append((m.version, m.frames))
        return callback

    def _on_decision(self, sample):
        d = msgpack.unpackb(sample.payload.to_bytes())
        with self.lock:
            self.decisions.append(d)

    def frames(self) -> int:
        with self.lock:
            return self.metrics[-1][1] if self.metrics else 0


def children(parent: int) -> dict[str, int]:
    """PIDs of the processes `tscl up` spawned, by name: each writes to logs/<name>.log on fd 1."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            target = os.readlink(entry / "fd" / "1")
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile, or not ours to read
        m = re.search(r"/logs/([\w.-]+)\.log$", target)
        if ppid == parent and m:
            out[m.group(1)] = int(entry.name)
    return out


def log_times(path: Path, pattern: str) -> list[float]:
    """Wall-clock times of the log lines matching `pattern` (the services log `%(asctime)s name LEVEL ...`)."""
    out = []
    for line in path.read_text(errors="replace").splitlines() if path.exists() else []:
        if re.search(pattern, line):
            stamp = datetime.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
            out.append(stamp.timestamp())
    return out


def jsonl(path: Path) -> list[dict]:
    """Every line of a JSONL file, each of which must parse."""
    return [json.loads(line) for line in path.read_text().splitlines()]


def check_run_folder(run_dir: Path) -> dict[str, list[dict]]:
    """No half-written file: every file parses whole, every line of the logs parses, no temp file is left."""
    left = [p.name for p in run_dir.rglob("*.tmp")]
    assert not left, f"temp files of interrupted saves left behind: {left}"
    for p in run_dir.glob("*.json"):
        json.loads(p.read_text())
    out = {p.stem + p.suffix: jsonl(p) for p in run_dir.glob("*.jsonl")}
    for p in run_dir.glob("*.csv"):
        rows = list(csv.reader(p.read_text().splitlines()))
        assert rows and all(len(r) == len(rows[0]) for r in rows), f"{p.name}: a row of another width"
        if p.with_suffix(".jsonl").exists():
            assert len(rows) - 1 == len(out[p.stem + ".jsonl"]), f"{p.name} and its JSONL differ in rows"
    for p in (run_dir / "snapshots").glob("*.pt"):
        load_torch(p)
    for p in (run_dir / "eval_pending").glob("*.msgpack"):  # weights kept for an evaluation not yet made
        messages.decode(p.read_bytes(), messages.Weights)
    return out


def check_wire(wire: Wire) -> None:
    with wire.lock:
        for name, seen in (("weights", wire.weights), ("learner metrics", wire.metrics)):
            assert seen, f"no {name} seen"
            assert [v for v, _ in seen] == sorted(v for v, _ in seen), f"a {name} version went backwards on the wire"
            assert [f for _, f in seen] == sorted(f for _, f in seen), f"{name} frames went backwards on the wire"
        steps = [d["teacher_step"] for d in wire.decisions]
        assert steps and steps == sorted(steps), "a teacher step went backwards on the wire"


def check_decisions(logged: list[dict], wire: Wire) -> None:
    """One decision per episode (episodes_per_decision is 1), plus one per (re)join at the step it came:
    from row to row the step goes up by one, or stays equal only for a join (env -1). (step, worker, env)
    is not unique: a worker that rejoins twice with no episode between (two router restarts) gets two
    decisions at one step. What must hold is that each decision is published once, as it was logged."""
    assert logged
    for a, b in zip(logged, logged[1:]):
        assert (b["teacher_step"] - a["teacher_step"], b["env"] == -1) in ((1, False), (0, True)), (a, b)
    for d in logged:  # the manual schedule, by the learner frames each decision was made at
        assert d["subtask"] == TRAJECTORY_B[min(d["frames"] // PACING, 4)], d
    with wire.lock:
        published = list(wire.decisions)
    assert len({json.dumps(d, sort_keys=True) for d in published}) == len(published), "a decision published twice"
    # In the file, identical and in order (the wire misses those made while the observer was cut off, and
    # the file may hold decisions committed but not published when a kill came).
    kept = iter(logged)
    assert all(any(d == x for x in kept) for d in published), "a published decision is not in the file"


def first_after(times: list[float], t: float) -> float | None:
    return next((x for x in sorted(times) if x > t), None)


def rejoin_seconds(run_dir: Path, kills: list[tuple[str, float]], workers: int) -> list[float]:
    """Seconds from each kill to the killed service's work showing in the run folder again:
    learner: its next metrics row; teacher: its next decision (the rejoin decisions it makes at start);
    worker: the first update after its restart that trained on every worker's rollout; evaluator: its
    start-up line (it subscribes to the weights then); router / the whole tree: the next metrics row."""
    rows = jsonl(run_dir / "learner_metrics.jsonl")
    row_times = [r["time"] for r in rows]
    full_rounds = [r["time"] for r in rows if r["charts/workers"] == workers]
    decision_times = [d["time"] for d in jsonl(run_dir / run_folder.TEACHER_DECISIONS)] if (run_dir / run_folder.TEACHER_DECISIONS).exists() else []
    out = []
    for kind, t in kills:
        if kind == "teacher":
            back = first_after(decision_times, t)
        elif kind.startswith("w"):
            up_at = first_after(log_times(run_dir / "logs" / f"{kind}.log", rf"worker {kind} up"), t)
            back = None if up_at is None else first_after(full_rounds, up_at)
        elif kind == "evaluator":
            back = first_after(log_times(run_dir / "logs" / "evaluator.log", "evaluator up"), t)
        else:
            back = first_after(row_times, t)
        assert back is not None, f"{kind} killed at {t} never rejoined"
        out.append(back - t)
    return out


def figures(name: str, kills: list[tuple[str, float]], rejoin: list[float], backoff: list[float] | None = None,
            **extra) -> None:
    """Print the campaign's figures, and add them to TSCL_SOAK_FIGURES if set. `backoff`: the supervisor's
    wait before each restart, part of its rejoin time."""
    by_kind: dict[str, list[int]] = {}
    for i, (kind, _) in enumerate(kills):
        by_kind.setdefault(kind if not kind[1:].isdigit() else "worker", []).append(i)

    def stats(values: list[float]) -> dict[str, float]:
        return {"median": round(statistics.median(values), 1), "max": round(max(values), 1)}

    fig = {"kills": {k: len(v) for k, v in by_kind.items()},
           "rejoin_s": {k: stats([rejoin[i] for i in v]) for k, v in by_kind.items()}, **extra}
    if backoff is not None:
        fig["rejoin_after_backoff_s"] = {k: stats([rejoin[i] - backoff[i] for i in v]) for k, v in by_kind.items()}
    print(f"soak {name}: {json.dumps(fig)}")
    if FIGURES:
        path = Path(FIGURES)
        old = json.loads(path.read_text()) if path.exists() else {}
        path.write_text(json.dumps({**old, name: fig}, indent=1))


@pytest.mark.timeout(600 + 60 * KILLS)
def test_up_survives_sigkills_of_every_child_and_of_the_whole_tree(procs, endpoint, tmp_path):
    """KILLS SIGKILLs at random frames across the learner, teacher, evaluator and workers of one `tscl up`;
    then the whole tree is SIGKILLed and `tscl up --resume` finishes the run."""
    rng = np.random.default_rng(int(os.environ.get("TSCL_SOAK_SEED", "12")))
    run_dir = tmp_path / "run"
    budget = FRAMES_PER_KILL * (KILLS + 2)
    config = tmp_path / "soak.toml"
    # Enough restarts for the campaign; checkpoints often, so that kills fall mid-save too.
    config.write_text(f"[up]\nmax_restarts = {KILLS + 2}\n[learner]\ncheckpoint_every = 2\n")
    args = ("up", "--listen", endpoint, "--run", "soak", "--run-dir", str(run_dir), "--workers", "2",
            "--envs-per-worker", "4", "--frames", str(budget), "--curriculum", "manual", "--trajectory", "B",
            "--pacing", str(PACING), "--eval-every", str(budget // 4), "--eval-episodes", "2", "--no-progress",
            "--config", str(config))
    up = procs.start(*args, name="up")
    session = connect_to_up(endpoint, up, procs)
    kills: list[tuple[str, float]] = []
    killed: set[int] = set()
    try:
        wire = Wire(session, "soak")
        for mark in np.sort(rng.uniform(0.05, 0.75, KILLS)) * budget:
            wait_for(lambda: wire.frames() >= mark or up.poll() is not None, 240, what=f"{mark:.0f} frames")
            assert up.poll() is None, procs.log(up)
            # A child that is running (one killed before may still wait out its restart backoff), one never
            # killed first: every kind is killed, and no kill waits for a restart while training goes on.
            running = wait_for(lambda: {k: p for k, p in children(up.pid).items() if k in KINDS and p not in killed},
                               120, what="a running child")
            fresh = sorted(set(running) - {k for k, _ in kills})
            victim = str(rng.choice(fresh or sorted(running)))
            pid = running[victim]
            time.sleep(float(rng.uniform(0, 1.0)))  # anywhere in an update, a save or a commit
            os.kill(pid, signal.SIGKILL)
            kills.append((victim, time.time()))
            killed.add(pid)
            load_torch(run_dir / "checkpoint.pt")  # atomic files load at any moment
            json.loads((run_dir / run_folder.TEACHER_STATE).read_text())
        assert len({k for k, _ in kills}) == min(KILLS, len(KINDS)), kills
        wait_for(lambda: wire.frames() >= 0.8 * budget or up.poll() is not None, 240, what="80% of the budget")
        assert up.poll() is None, procs.log(up)
        # The supervisor notices a death within 0.2 s; the last kill may be that recent, so let it log every one
        # before the tree goes down (else the count of restarts below misses it).
        wait_for(lambda: len(re.findall(r" exited with -?\d+; restart", procs.log(up))) >= len(kills), 60,
                 what="the supervisor to see every kill")
        procs.stop(up, signal.SIGKILL)  # the whole process group at once: parent, children, the evaluator's child
        kills.append(("up", time.time()))
        before = {"frames": wire.frames(), "version": wire.metrics[-1][0], "step": wire.decisions[-1]["teacher_step"]}
        up2 = procs.start(*args, "--resume", name="up2")
        assert up2.wait(300 + 20 * KILLS) == 0, procs.log(up2)
        check_wire(wire)
        after = wire.metrics[-1]
        assert after[0] > before["version"] and after[1] >= budget > before["frames"], (before, after)
    finally:
        session.close()

    logs = check_run_folder(run_dir)
    ckpt = load_torch(run_dir / "checkpoint.pt")
    assert ckpt["frames"] >= budget and ckpt["version"] == logs["learner_metrics.jsonl"][-1]["version"]
    rows = logs["learner_metrics.jsonl"]
    assert [r["version"] for r in rows] == sorted({r["version"] for r in rows}), "a version repeated or went back"
    assert [r["frames"] for r in rows] == sorted(r["frames"] for r in rows)
    decisions = logs[run_folder.TEACHER_DECISIONS]
    check_decisions(decisions, wire)
    assert decisions[-1]["teacher_step"] > before["step"], "the teacher did not go on after --resume"
    # Not every subtask of B need be chosen: a teacher waiting out a 30 s restart backoff misses 2,000 frames.
    assert decisions[-1]["subtask"] == "M3S3"
    state = json.loads((run_dir / run_folder.TEACHER_STATE).read_text())
    assert state["curriculum"]["step"] == decisions[-1]["teacher_step"]
    assert json.loads((run_dir / "config.json").read_text())["up"]["run"] == "soak"
    evals = logs["eval.jsonl"] if "eval.jsonl" in logs else []
    assert evals and [r["frames"] for r in evals] == sorted({r["frames"] for r in evals})
    assert evals[-1]["frames"] >= budget
    # Every child that died was killed here (some while still starting), and each was restarted.
    exits = re.findall(r"(\S+) exited with (-?\d+); restart \d+ in (\d+) s", procs.log(up) + procs.log(up2))
    assert all(code == "-9" for _, code, _ in exits), exits
    restarts = {kind: sum(k == kind for k, _, _ in exits) for kind in KINDS}
    assert restarts == {kind: sum(k == kind for k, _ in kills) for kind in KINDS}, restarts
    delays = {kind: [float(d) for k, _, d in exits if k == kind] for kind in KINDS}
    backoff = [delays[kind].pop(0) if kind in delays else 0.0 for kind, _ in kills]
    figures("up", kills, rejoin_seconds(run_dir, kills, workers=2), backoff,
            restarts=restarts, frames=rows[-1]["frames"], updates=len(rows))


ROUTER_RESTARTS = 2


@pytest.mark.timeout(600)
def test_services_started_separately_survive_router_restarts(procs, endpoint, tmp_path):
    """A standalone router SIGKILLed and started again twice under a learner, a teacher and two workers. The
    learner is async: a credit granted while the router is down is lost, and the workers must not starve."""
    rng = np.random.default_rng(int(os.environ.get("TSCL_SOAK_SEED", "12")) + 1)
    run_dir = tmp_path / "run"
    budget = FRAMES_PER_KILL * 6
    router = procs.start("router", "--listen", endpoint, name="router")
    session = connect_to_up(endpoint, router, procs)
    kills: list[tuple[str, float]] = []
    try:
        wire = Wire(session, "r")
        learner = procs.start("learner", "--connect", endpoint, "--run", "r", "--run-dir", str(run_dir), "--mode", "async",
                              "--frames", str(budget), name="learner")
        teacher = procs.start("teacher", "--connect", endpoint, "--run", "r", "--run-dir", str(run_dir),
                              "--curriculum", "manual", "--trajectory", "B", "--pacing", str(PACING), name="teacher")
        workers = [procs.start("worker", "--connect", endpoint, "--run", "r", "--id", f"w{i}", "--envs", "4",
                               "--seed", str(i), name=f"w{i}") for i in range(2)]
        for k, mark in enumerate(np.sort(rng.uniform(0.15, 0.6, ROUTER_RESTARTS)) * budget):
            wait_for(lambda: wire.frames() >= mark or learner.poll() is not None, 240, what=f"{mark:.0f} frames")
            assert learner.poll() is None, procs.log(learner)
            procs.stop(router, signal.SIGKILL)
            time.sleep(float(rng.uniform(0.5, 3.0)))  # the others retry meanwhile
            router = procs.start("router", "--listen", endpoint, name=f"router{k + 2}")
            kills.append(("router", time.time()))  # rejoin times count from the new router's start
        assert learner.wait(300) == 0, procs.log(learner)
        assert all(p.poll() is None for p in (teacher, *workers)), "a service died with the router"
        check_wire(wire)
        assert wire.metrics[-1][1] >= budget
    finally:
        session.close()
    logs = check_run_folder(run_dir)
    rows = logs["learner_metrics.jsonl"]
    assert [r["version"] for r in rows] == list(range(1, len(rows) + 1)) and rows[-1]["frames"] >= budget
    assert load_torch(run_dir / "checkpoint.pt")["version"] == rows[-1]["version"]
    assert procs.stop(teacher) == 0, procs.log(teacher)
    decisions = jsonl(run_dir / run_folder.TEACHER_DECISIONS)
    check_decisions(decisions, wire)
    assert decisions[-1]["time"] > kills[-1][1], "the teacher decided nothing after the last router restart"
    figures("router", kills, rejoin_seconds(run_dir, kills, workers=2), restarts={"router": ROUTER_RESTARTS},
            frames=rows[-1]["frames"], updates=len(rows))
