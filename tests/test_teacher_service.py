"""The teacher service (issue 4): the network-free state machine, then over real zenoh on loopback."""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import threading
import time

import msgpack
import numpy as np
import pytest

from common.curricula.config import CurriculumConfig
from common.runtime import run_folder
from common.wire import messages, topics
from services.teacher import Teacher, TeacherConfig
from tests.conftest import FakeClock, connect_to_up, wait_for

DECISION_FIELDS = {"v", "kind", "teacher_step", "curriculum", "worker", "env", "subtask", "reward", "q", "probs",
                   "frames", "time"}


def teacher(**curriculum) -> Teacher:
    return Teacher(TeacherConfig(curriculum=CurriculumConfig(**curriculum)))


def episode(subtask: str = "M1S1", ret: float = 0.5, worker: str = "w0", env: int = 0) -> messages.Episode:
    return messages.Episode(worker=worker, env=env, subtask=subtask, ret=ret, success=ret > 0, length=12, seed=7,
                            policy_version=3, outcome="success" if ret > 0 else "timeout")


def without_time(out):
    if out is None:
        return None
    assignment, decision = out
    return assignment, dataclasses.replace(decision, time=0.0)


# --- the state machine, no network ------------------------------------------------------------


@pytest.mark.parametrize("name", ["online", "sampling", "manual", "naive"])
def test_a_new_worker_gets_one_assignment_for_all_its_slots(name):
    t = teacher(name=name, episodes_per_decision=2)
    assignment, decision = t.on_worker("w0")
    assert (assignment.worker, assignment.env) == ("w0", -1)
    assert assignment.episodes == (10 if name == "naive" else 2)  # naive asks for `window` episodes
    assert assignment.subtask in t.grid.ids
    assert (decision.worker, decision.env, decision.subtask) == ("w0", -1, assignment.subtask)
    assert decision.curriculum == name and decision.teacher_step == assignment.teacher_step == 0
    assert set(decision.probs) == set(t.grid.ids) and math.isclose(sum(decision.probs.values()), 1.0)
    # Both messages pass our own decoder (the field checks of the wire).
    for m in (assignment, decision):
        assert messages.decode(messages.encode(m), type(m)) == m


def test_each_slot_counts_down_its_own_episodes():
    t = teacher(name="online", episodes_per_decision=3)
    t.on_worker("w0")
    # Slot 0 and slot 1 interleaved: each decides again after its own third episode.
    assert t.on_episode(episode(env=0)) is None
    assert t.on_episode(episode(env=1)) is None
    assert t.on_episode(episode(env=0)) is None
    assert t.on_episode(episode(env=1)) is None
    out = t.on_episode(episode(env=0))
    assert out is not None
    assignment, decision = out
    assert (assignment.worker, assignment.env, assignment.episodes) == ("w0", 0, 3)
    assert decision.env == 0 and decision.teacher_step == 5  # five episode results seen
    assert t.on_episode(episode(env=1)) is not None
    # Slot 0 starts a fresh countdown of 3 from its new assignment.
    assert [t.on_episode(episode(env=0)) is None for _ in range(3)] == [True, True, False]
    # A worker that rejoins gets all slots afresh: its old countdowns are forgotten.
    t.on_episode(episode(env=1))
    t.on_worker("w0")
    assert [t.on_episode(episode(env=1)) is None for _ in range(3)] == [True, True, False]


def test_a_worker_never_announced_gets_a_decision_per_episode():
    t = teacher(name="online", episodes_per_decision=3)
    out = t.on_episode(episode(worker="stranger", env=4))
    assert out is not None and (out[0].worker, out[0].env) == ("stranger", 4)
    # ... after which its slot counts down the assigned episodes like any other.
    assert t.on_episode(episode(worker="stranger", env=4)) is None


@pytest.mark.parametrize("bad", [dict(subtask="M9S9"), dict(subtask="m1s1"), dict(worker="*"), dict(worker="a b")])
def test_a_bad_episode_raises_value_error_and_changes_nothing(bad):
    t = teacher(name="online")
    t.on_worker("w0")
    t.on_episode(episode())
    before = json.dumps(t.state_dict(), sort_keys=True)
    with pytest.raises(ValueError):
        t.on_episode(episode(**bad))
    assert json.dumps(t.state_dict(), sort_keys=True) == before


def random_episodes(n: int, seed: int, subtasks) -> list[messages.Episode]:
    rng = np.random.default_rng(seed)
    return [episode(subtask=str(rng.choice(subtasks)), ret=float(rng.uniform(0, 1)), worker=f"w{rng.integers(2)}",
                    env=int(rng.integers(3))) for _ in range(n)]


@pytest.mark.parametrize("name", ["online", "window", "sampling", "naive", "uniform", "manual"])
def test_state_round_trip_continues_identically(name):
    kw = dict(name=name, episodes_per_decision=2, tau=0.05, pacing=7, seed=3)
    a = teacher(**kw)
    ids = list(a.grid.ids)
    history = random_episodes(150, 1, ids)
    future = random_episodes(150, 2, ids)
    a.on_worker("w0")
    a.on_worker("w1")
    for i, e in enumerate(history):
        a.frames = i  # learner frames move on: manual pacing changes subtask every 7
        a.on_episode(e)
    saved = json.loads(json.dumps(a.state_dict()))  # through JSON, as on disk
    b = teacher(**kw)
    b.load_state_dict(saved)
    fresh = teacher(**kw)  # no state: shows that the comparison below can fail
    outs = {"a": [], "b": [], "fresh": []}
    for i, e in enumerate(future):
        for key, t in (("a", a), ("b", b), ("fresh", fresh)):
            t.frames = len(history) + i
            outs[key].append(without_time(t.on_episode(e)))
        if i == 75:
            for key, t in (("a", a), ("b", b), ("fresh", fresh)):
                outs[key].append(without_time(t.on_worker("w1")))
    assert sum(o is not None for o in outs["a"]) > 10
    assert outs["b"] == outs["a"]
    assert outs["fresh"] != outs["a"]
    assert b.state_dict() == a.state_dict()


# --- over real zenoh -------------------------------------------------------------------------


class Client:
    """The test's own zenoh client: a fake worker (liveliness token, episodes) and a listener."""

    def __init__(self, endpoint: str, run: str = "t", worker: str = "w0"):
        from common.wire.transport import ZenohOptions, open_session, reliable_publisher

        self.run, self.worker = run, worker
        self.session = open_session(ZenohOptions(mode="client", connect=(endpoint,)))
        self.lock = threading.Lock()
        self.assignments: list[bytes] = []
        self.decisions: list[tuple[float, bytes]] = []
        self.session.declare_subscriber(topics.assignment(run, worker), lambda s: self._add(self.assignments, s.payload.to_bytes()))
        self.session.declare_subscriber(topics.decisions(run),
                                        lambda s: self._add(self.decisions, (time.monotonic(), s.payload.to_bytes())))
        # BLOCK, like a real worker: with DROP the episode right after a 70 KB garbage payload can be lost.
        self.episode_pub = reliable_publisher(self.session, topics.episodes(run, worker))
        self.token = None

    def _add(self, where: list, item) -> None:
        with self.lock:
            where.append(item)

    def join(self) -> None:
        self.token = self.session.liveliness().declare_token(topics.alive(self.run, "worker", self.worker))

    def alive(self, role: str) -> bool:
        return any(r.ok is not None for r in self.session.liveliness().get(topics.alive(self.run, role), timeout=1.0))

    def send(self, e: messages.Episode | bytes) -> None:
        self.episode_pub.put(e if isinstance(e, bytes) else messages.encode(e))

    def decoded(self) -> list[dict]:
        with self.lock:
            return [msgpack.unpackb(p) for _, p in self.decisions]

    def got_assignments(self) -> list[messages.Assignment]:
        with self.lock:
            return [messages.decode(p, messages.Assignment) for p in self.assignments]

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def client(endpoint):
    clients = []

    def make(**kw):
        clients.append(Client(endpoint, **kw))
        return clients[-1]

    yield make
    for c in clients:
        c.close()


def start_teacher(procs, endpoint, run_dir, *extra, name="teacher"):
    return procs.start("teacher", "--connect", endpoint, "--run", "t", "--run-dir", str(run_dir), *extra, name=name)


def garbage() -> list[bytes]:
    good = msgpack.unpackb(messages.encode(episode()))
    return [
        b"\xc1 not msgpack",
        messages.encode(episode())[:-5],  # truncated
        msgpack.packb({**good, "v": 99}),  # wrong schema version
        msgpack.packb({**good, "ret": float("nan")}),  # NaN
        msgpack.packb({**good, "subtask": "M9S9"}),  # unknown subtask
        msgpack.packb({**good, "worker": "w1"}),  # another worker's id on w0's key
        msgpack.packb({**good, "kind": "decision"}),
        msgpack.packb([1, 2, 3]),
        b"\x00" * (70 * 1024),  # over the 64 KiB limit
    ]


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_teacher_over_zenoh_survives_garbage_and_sigkill(procs, endpoint, tmp_path, client):
    run_dir = tmp_path / "run"
    procs.start("router", "--listen", endpoint, name="router")
    t1 = start_teacher(procs, endpoint, run_dir, "--curriculum", "online")
    c = client()
    wait_for(lambda: c.alive("teacher") or t1.poll() is not None, 60, what="the teacher's liveliness token")
    assert t1.poll() is None, procs.log(t1)

    # Joining: one assignment for every slot, and its decision.
    c.join()
    wait_for(lambda: c.assignments, 10, what="the all-slots assignment")
    first = c.got_assignments()[0]
    assert (first.worker, first.env, first.episodes, first.teacher_step) == ("w0", -1, 1, 0)
    wait_for(lambda: c.decisions, 10, what="the first decision")

    # Episodes: one decision per episode (episodes_per_decision is 1), for the episode's slot.
    for i in range(20):
        c.send(episode(subtask=first.subtask, ret=i / 20, env=i % 4))
    wait_for(lambda: len(c.decisions) >= 21, 10, what="a decision per episode")
    rows = c.decoded()  # plain msgpack, not our decoder
    for r in rows:
        assert set(r) == DECISION_FIELDS, r
        assert (r["v"], r["kind"], r["curriculum"], r["worker"]) == (messages.SCHEMA_VERSION, "decision", "online", "w0")
        assert r["subtask"] in r["probs"] and math.isclose(sum(r["probs"].values()), 1.0)
        assert set(r["q"]) == set(r["probs"]) and isinstance(r["frames"], int) and r["time"] > 1e9
    assert [r["teacher_step"] for r in rows] == list(range(21))
    assert [r["env"] for r in rows] == [-1] + [i % 4 for i in range(20)]
    # Online rewards: the join's decision has none; then return minus the subtask's previous one.
    assert rows[0]["reward"] is None
    assert [r["reward"] for r in rows[1:4]] == pytest.approx([0.0, 0.05, 0.05])
    assert [(a.env, a.subtask) for a in c.got_assignments()[1:]] == [(r["env"], r["subtask"]) for r in rows[1:]]

    # Garbage on the episodes topic: rejected, counted, and the teacher goes on deciding.
    for payload in garbage():
        c.send(payload)
    c.send(episode(subtask="M2S2", ret=0.9, env=1))
    wait_for(lambda: any(r["env"] == 1 and r["teacher_step"] == 21 for r in c.decoded()[21:]), 10,
             what="a decision after the garbage")
    time.sleep(0.5)
    assert [(r["worker"], r["env"]) for r in c.decoded()[21:]] == [("w0", 1)], "garbage must not produce decisions"
    assert t1.poll() is None, procs.log(t1)
    assert "rejected episode" in procs.log(t1)

    # Episodes keep flowing while the state file is read over and over, then SIGKILL, then --resume.
    state_path = run_dir / run_folder.TEACHER_STATE
    sending, reads = threading.Event(), []

    def feed():
        i = 0
        while sending.is_set():
            c.send(episode(subtask=c.got_assignments()[-1].subtask, ret=(i % 10) / 10, env=i % 4))
            i += 1
            time.sleep(0.005)

    def read_state():
        while sending.is_set():
            if state_path.exists():
                reads.append(json.loads(state_path.read_text())["curriculum"]["step"])  # raises if half-written

    sending.set()
    threads = [threading.Thread(target=feed), threading.Thread(target=read_state)]
    for th in threads:
        th.start()
    try:
        wait_for(lambda: reads and reads[-1] > 200, 30, what="saved state past step 200")
        procs.stop(t1, signal.SIGKILL)
        killed_at = len(c.decisions)
        saved_step = json.loads(state_path.read_text())["curriculum"]["step"]
        t2 = start_teacher(procs, endpoint, run_dir, "--curriculum", "online", "--resume", name="teacher2")
        wait_for(lambda: len(c.decisions) > killed_at + 50 or t2.poll() is not None, 60, what="decisions after --resume")
        assert t2.poll() is None, procs.log(t2)
    finally:
        sending.clear()
        for th in threads:
            th.join(10)
    assert len(reads) > 20 and reads == sorted(reads), "the saved step only grows, and every read was valid JSON"
    after = [r["teacher_step"] for r in c.decoded()[killed_at:]]
    assert saved_step > 200 and min(after) >= saved_step, (saved_step, after[:5])
    assert after == sorted(after)
    # The resumed teacher re-assigns the joined worker's slots (its liveliness token is seen again).
    assert any(a.env == -1 for a in c.got_assignments()[killed_at:])
    procs.stop(t2)
    logged = [json.loads(line) for line in (run_dir / run_folder.TEACHER_DECISIONS).read_text().splitlines()]
    assert all(set(r) == DECISION_FIELDS for r in logged)
    assert json.loads(state_path.read_text())["curriculum"]["step"] >= after[-1]


def decisions_logged(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / run_folder.TEACHER_DECISIONS).read_text().splitlines()]


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_teacher_killed_again_and_again_never_repeats_or_loses_a_decision(procs, endpoint, tmp_path, client):
    """Issue 12: SIGKILLs at random points of a steady stream of episodes, each followed by --resume."""
    run_dir = tmp_path / "run"
    procs.start("router", "--listen", endpoint, name="router")
    c = client()
    c.join()
    sending = threading.Event()
    rng = np.random.default_rng(12)

    def feed():
        i = 0
        while sending.is_set():
            subtask = c.got_assignments()[-1].subtask if c.assignments else "M1S1"
            c.send(episode(subtask=subtask, ret=float(rng.uniform(0, 1)), env=i % 4))
            i += 1
            time.sleep(0.003)

    t = start_teacher(procs, endpoint, run_dir, "--curriculum", "online", "--resume")  # nothing to resume yet
    feeder = threading.Thread(target=feed)
    sending.set()
    feeder.start()
    try:
        for k in range(4):
            seen = len(c.decisions)
            wait_for(lambda: len(c.decisions) > seen + 150 or t.poll() is not None, 60, what="decisions")
            assert t.poll() is None, procs.log(t)
            time.sleep(float(rng.uniform(0, 0.2)))  # a random point: mid-commit, mid-append or mid-publish
            procs.stop(t, signal.SIGKILL)
            t = start_teacher(procs, endpoint, run_dir, "--curriculum", "online", "--resume", name=f"teacher{k + 2}")
        seen = len(c.decisions)
        wait_for(lambda: len(c.decisions) > seen + 150 or t.poll() is not None, 60, what="decisions after the last kill")
    finally:
        sending.clear()
        feeder.join(10)
    assert procs.stop(t) == 0, procs.log(t)
    wire, logged = c.decoded(), decisions_logged(run_dir)
    assert all(set(r) == DECISION_FIELDS for r in logged)
    steps = [r["teacher_step"] for r in logged]
    # Nothing goes back, on the wire or in the file.
    assert steps == sorted(steps), "a teacher step went backwards in the decisions file"
    assert [r["teacher_step"] for r in wire] == sorted(r["teacher_step"] for r in wire)
    # One decision per episode (episodes_per_decision is 1) and one per join: from one row to the next the
    # step goes up by one, or stays for a join's all-slots decision. Nothing repeated, nothing missing.
    for a, b in zip(logged, logged[1:]):
        assert (b["teacher_step"] - a["teacher_step"], b["env"] == -1) in ((1, False), (0, True)), (a, b)
    assert sum(r["env"] == -1 for r in logged) == 5  # the first start and each of the 4 restarts
    # Every published decision is in the file, identical and in order (the file may also hold one that
    # was committed but not yet published when a kill came).
    kept = iter(logged)
    assert all(any(r == x for x in kept) for r in wire), "a published decision is missing from the file"
    assert len(wire) >= len(logged) - 4 * 64
    # The curriculum saved is the one behind the last decision kept.
    state = json.loads((run_dir / run_folder.TEACHER_STATE).read_text())
    assert state["curriculum"]["step"] == steps[-1]
    assert state["curriculum"]["algo"]["q"] == logged[-1]["q"]


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_monitor_json_prints_one_decision_per_line(procs, endpoint, tmp_path, client):
    procs.start("router", "--listen", endpoint, name="router")
    mon = procs.start("monitor", "--json", "--run", "t", "--connect", endpoint, name="monitor")
    c = client()
    wait_for(lambda: c.alive("monitor") or mon.poll() is not None, 60, what="the monitor's liveliness token")
    assert mon.poll() is None, procs.log(mon)
    pub = c.session.declare_publisher(topics.decisions("t"))
    sent = []
    for i in range(5):
        d = messages.Decision(teacher_step=i, curriculum="online", worker="w0", env=i - 1, subtask="M1S2",
                              reward=None if i == 0 else i / 10, q={"M1S1": 0.25, "M1S2": -0.5},
                              probs={"M1S1": 0.4, "M1S2": 0.6}, frames=100 * i, time=time.time())
        sent.append(d)
        pub.put(messages.encode(d))
        if i == 2:
            pub.put(b"\xc1 garbage")  # skipped, not printed, and the monitor goes on

    def lines():
        return [json.loads(x) for x in procs.log(mon).splitlines() if x.startswith("{")]

    wait_for(lambda: len(lines()) >= 5, 15, what="five JSON lines")
    time.sleep(0.5)
    got = lines()
    assert len(got) == 5
    assert got == [{"v": messages.SCHEMA_VERSION, "kind": "decision", **dataclasses.asdict(d)} for d in sent]
    assert mon.poll() is None
    assert procs.stop(mon) == 0


# --- the whole system (needs the household env) -----------------------------------------------


def episodes_of_up(procs, endpoint: str, *args: str) -> list[messages.Episode]:
    """Run `tscl up ARGS` to its end on `endpoint`; every episode message it published."""
    up = procs.start("up", "--listen", endpoint, *args, "--no-progress", name="up")
    session = connect_to_up(endpoint, up, procs)
    got: list[messages.Episode] = []
    try:
        session.declare_subscriber(topics.episodes("default"),
                                   lambda s: got.append(messages.decode(s.payload.to_bytes(), messages.Episode)))
        assert up.wait(240) == 0, procs.log(up)
    finally:
        session.close()
    return got


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_up_with_the_target_curriculum_never_runs_the_default_subtask(procs, endpoint, tmp_path):
    # The workers' slots reset onto [up] subtask (M1S1) before the teacher's first assignment
    # comes; the assignment must replace those episodes, not follow them.
    got = episodes_of_up(procs, endpoint, "--run-dir", str(tmp_path / "run"), "--workers", "1", "--envs-per-worker", "4",
                         "--frames", "4000", "--curriculum", "target")
    assert got, "no episodes seen"
    assert {e.subtask for e in got} == {"M3S3"}, sorted((e.env, e.subtask) for e in got)


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_up_with_a_manual_curriculum_follows_its_pacing(procs, endpoint, tmp_path):
    run_dir = tmp_path / "run"
    episodes = [(e.worker, e.env, e.subtask) for e in episodes_of_up(
        procs, endpoint, "--run-dir", str(run_dir), "--workers", "2", "--envs-per-worker", "4", "--frames", "3000",
        "--curriculum", "manual", "--trajectory", "B", "--pacing", "1000")]

    decisions = [json.loads(line) for line in (run_dir / run_folder.TEACHER_DECISIONS).read_text().splitlines()]
    assert decisions and all(set(d) == DECISION_FIELDS and d["curriculum"] == "manual" for d in decisions)
    trajectory_b = ["M1S1", "M2S1", "M2S2", "M3S2", "M3S3"]
    # Every decision follows the pacing function of the learner frames it was made at.
    for d in decisions:
        assert d["subtask"] == trajectory_b[min(d["frames"] // 1000, 4)], d
    chosen = [d["subtask"] for d in decisions]
    assert chosen[0] == "M1S1" and {"M1S1", "M2S1", "M2S2"} <= set(chosen), sorted(set(chosen))
    assert chosen == sorted(chosen, key=trajectory_b.index), "subtasks only move forward along trajectory B"
    # The workers ran what they were assigned: per slot, the subtasks go forward along B, and
    # each slot's episodes after the first change are no older than one assignment behind.
    assert episodes, "no episodes seen"
    assert {s for _, _, s in episodes} >= {"M1S1", "M2S1"}
    by_slot: dict[tuple[str, int], list[str]] = {}
    for w, env, s in episodes:
        by_slot.setdefault((w, env), []).append(s)
    for slot, seq in by_slot.items():
        assert seq == sorted(seq, key=trajectory_b.index), (slot, seq)
        assert set(seq) <= set(chosen), (slot, seq)
    state = json.loads((run_dir / run_folder.TEACHER_STATE).read_text())
    assert state["curriculum"]["step"] >= len(episodes) * 0.9


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_up_with_a_manual_curriculum_that_advances_on_success_moves_on_before_its_pacing(procs, endpoint, tmp_path):
    run_dir, config = tmp_path / "run", tmp_path / "advance.toml"
    # One success in the current subtask's last episode is mastery here: a random policy succeeds
    # now and then, so the trajectory runs on long before its pacing (1M frames) would move it.
    config.write_text("[curriculum]\nname = 'manual'\ntrajectory = 'A'\npacing = 1_000_000\nadvance_at = 1.0\n"
                      "advance_window = 1\n")
    episodes = episodes_of_up(procs, endpoint, "--run-dir", str(run_dir), "--workers", "2", "--envs-per-worker", "4",
                              "--frames", "6000", "--config", str(config))
    decisions = [json.loads(line) for line in (run_dir / run_folder.TEACHER_DECISIONS).read_text().splitlines()]
    chosen = [d["subtask"] for d in decisions]
    trajectory_a = ["M1S1", "M2S1", "M3S1", "M3S2", "M3S3"]
    assert chosen[0] == "M1S1" and len(set(chosen)) >= 2, sorted(set(chosen))
    assert chosen == sorted(chosen, key=trajectory_a.index), "subtasks only move forward along trajectory A"
    # Each move came after a success on the subtask it left, reported before the decision.
    for before, after in zip(trajectory_a, trajectory_a[1:]):
        if after in chosen:
            assert any(e.subtask == before and e.success for e in episodes), (before, after)
    state = json.loads((run_dir / run_folder.TEACHER_STATE).read_text())["curriculum"]["algo"]
    # Stage 5 is past the trajectory: the target, M3S3, which is also A's last subtask.
    assert min(state["stage"], 4) == trajectory_a.index(chosen[-1]) and state["stage_start"] < 1_000_000


# --- tscl bench teacher ----------------------------------------------------------------------


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_bench_teacher_prints_figures(procs):
    p = procs.start("bench", "teacher", "--curriculum", "online", "--episodes", "200", "--delay-episodes", "100",
                    "--repeats", "2", "--json", name="bench")
    assert p.wait(100) == 0, procs.log(p)
    rows = [json.loads(x) for x in procs.log(p).splitlines() if x.startswith("{")]
    assert [r["curriculum"] for r in rows] == ["online"]
    r = rows[0]
    assert r["episodes"] == 400 and r["delay_episodes"] == 200
    assert 0 < r["decisions_per_s_min"] <= r["decisions_per_s"] <= r["decisions_per_s_max"]
    assert 0 < r["delay_ms_p50"] <= r["delay_ms_p99"] and 0 < r["loaded_delay_ms_p50"] <= r["loaded_delay_ms_p99"]
    assert 0 < r["cpu_ms_per_decision"] < 50  # about 0.5 ms; /proc counts in 10 ms ticks, hence 100 a repeat


def test_bench_teacher_refuses_a_bad_curriculum(procs):
    p = procs.start("bench", "teacher", "--curriculum", "bogus", name="bench")
    assert p.wait(60) == 2
    out = procs.log(p)
    assert "curriculum.name must be one of" in out and "Traceback" not in out


class FakeJournal:
    def __init__(self):
        self.ok = True
        self.commits: list[list[str]] = []

    def commit(self, state: dict, rows: list[str]) -> bool:
        if self.ok:
            self.commits.append(rows)
        return self.ok


def test_a_decision_is_committed_at_once_and_published_after_its_commit():
    from services.teacher import Outbox

    t, journal, clock, published = teacher(name="online"), FakeJournal(), FakeClock(), []
    outbox = Outbox(journal, t, lambda a, d: published.append((a.worker, len(journal.commits))), 1.0, clock)
    outbox.add(t.on_worker("w0"))
    outbox.add(None)  # an episode that decided nothing
    assert outbox.blocked
    outbox.tick()
    assert len(journal.commits) == 1 and len(journal.commits[0]) == 1 and published == [("w0", 1)]
    assert not outbox.blocked


def test_a_failed_commit_blocks_new_decisions_and_is_retried_every_save_interval():
    from services.teacher import Outbox

    t, journal, clock, published = teacher(name="online"), FakeJournal(), FakeClock(), []
    outbox = Outbox(journal, t, lambda a, d: published.append(a.worker), 1.0, clock)
    journal.ok = False
    outbox.add(t.on_worker("w0"))
    outbox.tick()
    assert outbox.blocked and outbox.failing and published == []
    journal.ok = True
    clock.t += 0.5
    outbox.tick()  # a retry waits for the save interval
    assert outbox.blocked and journal.commits == []
    clock.t += 0.6
    outbox.tick()
    assert not outbox.blocked and not outbox.failing and published == ["w0"] and len(journal.commits) == 1


def test_episodes_that_decide_nothing_are_saved_every_save_interval_only():
    from services.teacher import Outbox

    t, journal, clock = teacher(name="online"), FakeJournal(), FakeClock()
    outbox = Outbox(journal, t, lambda a, d: None, 1.0, clock)
    outbox.dirty = True
    outbox.tick()
    assert journal.commits == []
    clock.t += 1.0
    outbox.tick()
    assert journal.commits == [[]] and not outbox.dirty
    clock.t += 5.0
    outbox.tick()  # nothing new: nothing saved
    assert journal.commits == [[]]
