"""The evaluator: learner weights in, held-out success and return out (paper figs. 4-7).

Wiring only: acting is `common.agent.policy`, the episodes are `common.rl.evaluation.evaluate` on the
evaluation seed range (layouts never trained on). Each time the learner's frames pass the
next multiple of `eval_every`, or the budget (`max_frames`, which need not be a multiple),
the first weights at or past that mark are evaluated with the greedy and the sampled policy
on every subtask in `subtasks`, and published as `Metrics(source="eval")` on `metrics/eval`
and appended to `<run_dir>/eval.csv` and `eval.jsonl`, keyed by the learner frames of the
weights evaluated.

Marks are found on arrival: zenoh's callback looks at each weights payload's frames and
queues only the first one at or past the next mark, so neither a slow evaluation nor a starved
main loop makes a mark disappear: it is evaluated late, on its own weights (the rules are
`services.marks`).
The episodes run in a child process under SCHED_IDLE (else at a higher nice value) with one
torch thread, so that training keeps the CPU and evaluation uses what it leaves idle; this
process, which talks to zenoh, only relays (niced; a starved relay would stall zenoh).
Measured on 2 shared cores, `tscl up --frames 40000` (2 workers x 16 envs, sync), evaluating
64 + 64 episodes every 2000 frames: learner frames/s median 2622 with the evaluator against
2687 without (6 interleaved pairs, -2.4%). Where training leaves next to no idle CPU (the student
preset's 2 learner threads: a 7 CPU-s evaluation took 220 s, and the marks fell 2M frames behind),
more than `max_behind` marks waiting lift the evaluations to this process's priority until they
have caught up (then 60-90 s each); once training is over, the evaluations left run lifted
(`services.marks.lifted`). With `max_frames`, the evaluator exits by itself once weights at or
past the budget are evaluated (`tscl up` waits for that last point).

Metrics (docs/metrics), per subtask S and policy P (greedy: argmax actions; sampled: drawn from pi):
  eval/S/success_P, eval/S/return_P, eval/S/length_P
  eval/S/all/<outcome>_P, eval/S/<facet>/<value>/<outcome>_P   episodes by how they ended (common.rl.outcomes)
eval.jsonl keeps the outcome counts structured, under "outcomes" ({S: {P: counts}}); eval.csv and the
metrics message have them flat, under the names above (the CSV's columns are every one of them).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from common.env.factory import EnvConfig
from common.rl import outcomes
from common.rl.model import ModelConfig
from common.runtime import run_folder
from common.runtime.lifecycle import lower_priority, restore_priority
from common.wire import messages, topics
from common.wire.transport import Inbox, Rejections, ZenohOptions, decode_or_count, open_session
from services.marks import Backlog, MarkGate, frames_of, lifted, next_mark

log = logging.getLogger("tscl.evaluator")

POLICIES = ("greedy", "sampled")


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    run: str = "default"
    """Run name: every key expression lives under tscl/<run>/."""
    run_dir: str = "runs/default"
    """Folder of eval.csv and eval.jsonl."""
    eval_every: int = 100_000
    """Learner frames between evaluations (one also at frame 0, the initial weights)."""
    episodes: int = 64
    """Episodes per subtask and policy, on seeds first_seed, first_seed+1, ... of the evaluation range."""
    subtasks: tuple[str, ...] | None = None
    """Subtasks to evaluate on (default: the [env] grid's target task)."""
    policies: tuple[str, ...] = POLICIES
    """greedy (argmax of pi) and/or sampled (actions drawn from pi, with a fixed seed per evaluation)."""
    batch: int = 256
    """Environments stepped together in one evaluation batch. Inference costs about the same for 32
    or 200 observations, so wide batches are cheap: 200 untrained M3S3 episodes took 2.8 CPU-s in
    batches of 32 and 0.8 in one batch of 200."""
    max_frames: int = 0
    """Exit once weights with at least this many frames are evaluated (0: run until stopped)."""
    resume: bool = False
    """Continue after the last row of eval.csv instead of starting again at frame 0."""
    seed: int = 0
    """Seed of the sampled policy's action draws (the same at every evaluation)."""
    idle: bool = True
    """Linux: run the episodes under SCHED_IDLE, on CPU time that training leaves idle (a nice
    value alone still takes a share of a core from a worker, and sync rounds wait for the slowest)."""
    nice: int = 10
    """Added to the nice value of this (relaying) process, and of the evaluation process where
    SCHED_IDLE is off or unavailable (0: same priority)."""
    max_behind: int = 3
    """Marks waiting (the one being evaluated included) past which the evaluations leave idle CPU
    for this process's priority (its nice value) until one is left (0: never)."""
    threads: int = 1
    """torch threads for inference."""
    device: str = "cpu"
    """torch device for inference (cpu, cuda, ...)."""
    tensorboard: bool = True
    """Also write the metrics as TensorBoard events under <run_dir>/tb."""
    max_message_bytes: int = 16 * 2**20
    """Larger weights payloads are refused before decoding."""
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    model: ModelConfig = field(default_factory=ModelConfig)
    """Must match the learner's model."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """Must be the run's (the learner's weights say which it is)."""

    def __post_init__(self) -> None:
        from common.rl.rollout import EVAL_SEEDS

        topics.check_name(self.run, "run")
        if self.subtasks is None or isinstance(self.subtasks, list):
            object.__setattr__(self, "subtasks", (self.env.grid.target,) if self.subtasks is None else tuple(self.subtasks))
        if isinstance(self.policies, list):
            object.__setattr__(self, "policies", tuple(self.policies))
        for name, lo, hi in (("eval_every", 1, 2**62), ("episodes", 1, EVAL_SEEDS[1] - EVAL_SEEDS[0]), ("batch", 1, 4096),
                             ("max_frames", 0, 2**62), ("nice", 0, 19), ("max_behind", 0, 2**31), ("threads", 1, 256),
                             ("max_message_bytes", 1024, 2**31)):
            if not lo <= getattr(self, name) <= hi:
                raise ValueError(f"eval.{name} must be in [{lo}, {hi}], got {getattr(self, name)}")
        if not self.subtasks:
            raise ValueError("eval.subtasks must name at least one subtask")
        from common.rl.model import resolve_device

        resolve_device(self.device, "eval.device")
        for s in self.subtasks:
            if s not in self.env.grid.ids:
                raise ValueError(f"eval.subtasks: {s!r} is not a subtask id (allowed: {', '.join(self.env.grid.ids)})")
        if not self.policies or not set(self.policies) <= set(POLICIES) or len(set(self.policies)) != len(self.policies):
            raise ValueError(f"eval.policies must be distinct values from {', '.join(POLICIES)}, got {list(self.policies)}")

    def columns(self) -> tuple[str, ...]:
        """eval.csv's columns: frames, version, time, the metrics of every subtask and policy, then their outcome
        counts (the same columns whatever the episodes: a facet an environment does not describe stays empty)."""
        return ("frames", "version", "time", *(
            f"eval/{s}/{m}_{p}" for s in self.subtasks for p in self.policies for m in ("success", "return", "length")),
            *(f"eval/{s}/{name}_{p}" for s in self.subtasks for p in self.policies for name in outcomes.flat_names()))


def last_evaluated(run_dir: Path) -> int | None:
    """Frames of the last complete row of eval.jsonl (the rows' source of truth), None if there is none."""
    from common.runtime.runlog import last_row

    row = last_row(Path(run_dir), run_folder.EVAL)
    return None if row is None else int(row["frames"])


def evaluate_weights(cfg: EvalConfig, weights: messages.Weights) -> tuple[dict[str, float], dict[str, dict]]:
    """The eval/ metrics of one weights message on every subtask and policy, and the outcome counts
    ({subtask: {policy: common.rl.outcomes.count}})."""
    from common.agent.policy import Policy
    from common.rl.evaluation import evaluate

    values: dict[str, float] = {}
    counts: dict[str, dict] = {}
    for p in cfg.policies:
        # A fresh policy per evaluation: the sampled one draws the same random numbers each time.
        policy = Policy(cfg.model, greedy=p == "greedy", seed=cfg.seed, device=cfg.device)
        policy.load(weights)
        for s in cfg.subtasks:
            r = evaluate(policy, s, cfg.episodes, batch=cfg.batch, env=cfg.env)
            values[f"eval/{s}/success_{p}"] = r["success_rate"]
            values[f"eval/{s}/return_{p}"] = r["mean_return"]
            values[f"eval/{s}/length_{p}"] = r["mean_length"]
            counts.setdefault(s, {})[p] = r["outcomes"]
    return values, counts


def flat_row(row: dict) -> dict:
    """An eval.jsonl row with its structured "outcomes" as flat eval/ names (eval.csv's, the metrics message's)."""
    flat = {k: v for k, v in row.items() if k != "outcomes"}
    for s, by_policy in row.get("outcomes", {}).items():
        for p, counts in by_policy.items():
            flat.update({f"eval/{s}/{name}_{p}": n for name, n in outcomes.flat(counts).items()})
    return flat


def _evaluations(cfg: EvalConfig, conn) -> None:
    """The evaluation process: weights payloads in, eval/ values (JSON) out, at the lowest priority.

    Apart from the zenoh process on purpose: a starved thread holding the GIL would stall the
    zenoh callbacks, the router's queue towards us would fill and, with congestion control
    BLOCK, hold up the weights on their way to the workers.
    """
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops us by closing the pipe
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s evaluations %(levelname)s %(message)s")
    import torch

    torch.set_num_threads(cfg.threads)  # the parent lowered our priority as soon as we started
    idle = hasattr(os, "SCHED_IDLE") and os.sched_getscheduler(0) == os.SCHED_IDLE
    log.info("evaluation process under %s", "SCHED_IDLE" if idle else f"nice {os.getpriority(os.PRIO_PROCESS, 0)}")
    while True:
        try:
            payload = conn.recv_bytes()
            cpu = time.process_time()
            values, counts = evaluate_weights(cfg, messages.decode(payload, messages.Weights))
            conn.send_bytes(json.dumps({"values": values, "outcomes": counts, "cpu_s": time.process_time() - cpu}).encode())
        except (EOFError, OSError):  # the parent closed the pipe: stop
            return


LIFTED = "this process's priority"


class _EvalProcess:
    """The evaluation process seen from here: payloads in, eval/ values out."""

    def __init__(self, cfg: EvalConfig, lowered: bool):
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_evaluations, args=(cfg, child), name="evaluations", daemon=True)
        self.proc.start()
        self.cfg = cfg
        # At once, so that even its imports (torch) run on idle CPU only.
        self.priority = lower_priority(self.proc.pid, idle=cfg.idle, nice=cfg.nice) if lowered else LIFTED
        child.close()
        # A payload is larger than the pipe's buffer: a thread sends it while the child, starved, takes its time.
        self.outbox: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=self._send, name="to-evaluations", daemon=True).start()

    def _send(self) -> None:
        while True:
            try:
                self.conn.send_bytes(self.outbox.get())
            except (OSError, ValueError):  # closed
                return

    def submit(self, payload: bytes) -> None:
        self.outbox.put(payload)

    def result(self) -> tuple[dict[str, float], dict[str, dict], float] | None:
        """(eval/ values, outcome counts, CPU seconds they took) of the evaluation submitted, None while it runs."""
        if not self.conn.poll(0):
            return None
        reply = json.loads(self.conn.recv_bytes())
        return reply["values"], reply["outcomes"], reply["cpu_s"]

    @property
    def lifted(self) -> bool:
        return self.priority == LIFTED

    def lower(self) -> None:
        self.priority = lower_priority(self.proc.pid, idle=self.cfg.idle, nice=self.cfg.nice)

    def lift(self) -> bool:
        """To this process's priority in place, where the system lets us (leaving SCHED_IDLE or
        lowering a nice value needs a privilege, else RLIMIT_NICE's leave); whether it worked."""
        restore_priority(self.proc.pid)
        try:
            same = (not hasattr(os, "SCHED_IDLE") or os.sched_getscheduler(self.proc.pid) != os.SCHED_IDLE) and \
                os.getpriority(os.PRIO_PROCESS, self.proc.pid) == os.getpriority(os.PRIO_PROCESS, 0)
        except OSError:  # exited: check_alive says so
            return False
        if same:
            self.priority = LIFTED
        return same

    def check_alive(self) -> None:
        if not self.proc.is_alive():
            raise RuntimeError(f"the evaluation process exited with {self.proc.exitcode}")

    def close(self, now: bool = False) -> None:
        self.conn.close()  # the evaluation process sees EOF and exits
        if now:
            self.proc.terminate()
        self.proc.join(5)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5)


class _SetAside:
    """Weights kept for a mark, on disk until evaluated, so that a restart (--resume) loses no mark."""

    def __init__(self, run_dir: Path, faults):
        from common.runtime.checkpoint import remove_stale_temps

        self.folder, self.faults = run_dir / run_folder.EVAL_PENDING, faults
        self.folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.folder / "*")  # left by a kill mid-save: this process is their only writer

    def path(self, frames: int) -> Path:
        return self.folder / f"{frames:015d}.msgpack"

    def save(self, frames: int, payload: bytes) -> None:
        from common.runtime.checkpoint import write_atomic

        # On a full disk the mark is still evaluated, but a restart before then loses it.
        self.faults.attempt(self.path(frames), write_atomic, self.path(frames), payload)

    def forget(self, frames: int) -> None:
        # Left on a read-only disk: --resume skips it, being at or below the last row.
        self.faults.attempt(self.path(frames), self.path(frames).unlink, True)

    def saved(self) -> list[Path]:
        return sorted(self.folder.glob("*.msgpack"))


class _Intake:
    """What reaches the evaluator: weights at or past each mark, kept in the backlog (and on disk) until
    evaluated (services.marks)."""

    def __init__(self, cfg: EvalConfig, run_dir: Path, done: int | None, faults):
        mark = 0 if done is None else next_mark(done, cfg.eval_every, cfg.max_frames)
        self.backlog = Backlog(mark, cfg.eval_every, cfg.max_frames)
        self.gate = MarkGate(mark, cfg.eval_every, cfg.max_frames)
        # One payload per mark at most: the queue only grows if the main loop is starved for many marks.
        self.inbox = Inbox(64, cfg.max_message_bytes, accept=self.gate)
        self.aside, self.rejections, self.check = _SetAside(run_dir, faults), Rejections(log), _check_shapes(cfg)

    def take(self, key: str, payload: bytes, saved: bool = False) -> None:
        """Keep weights that reach the next mark (on disk too, until evaluated)."""
        if not self.backlog.reaches(frames_of(payload)):
            return
        w = decode_or_count(payload, key, messages.Weights, self.rejections, self.check)
        if w is None:
            self.gate.reset(self.backlog.mark)
        elif self.backlog.reaches(w.frames):
            if not saved:
                self.aside.save(w.frames, payload)
            self.backlog.keep(w, payload)

    def take_back(self, resume: bool) -> None:
        """The weights set aside by the last run, with --resume; else, or if not needed any more, removed."""
        for path in self.aside.saved():
            kept = len(self.backlog)
            if resume:
                self.take(str(path), path.read_bytes(), saved=True)
            if len(self.backlog) == kept:
                path.unlink()  # not resuming, not valid, or not past the last row: done with
        self.gate.reset(self.backlog.mark)


def run(cfg: EvalConfig, stop: threading.Event) -> int:
    """Evaluate at every mark until stopped (or past max_frames); returns the evaluations made."""
    from common.runtime.checkpoint import DiskFaults
    from common.runtime.runlog import RunLog

    run_dir = Path(cfg.run_dir)
    # Rows at or below the last kept frames are never written again: evaluation resumes at the next mark.
    done = last_evaluated(run_dir) if cfg.resume else None
    faults = DiskFaults(log)
    intake = _Intake(cfg, run_dir, done, faults)
    intake.take_back(cfg.resume)
    if cfg.max_frames and done is not None and done >= cfg.max_frames:
        log.info("the budget's point (%d frames) is evaluated already: nothing left to evaluate", done)
        return 0
    backlog, runlog = intake.backlog, RunLog(run_dir, run_folder.EVAL, cfg.columns(), faults, tensorboard=cfg.tensorboard, tb_every=0.0,
                                      flatten=flat_row)
    child = _EvalProcess(cfg, lowered=True)
    evaluations, t0, cpu_total = 0, 0.0, 0.0
    with open_session(cfg.zenoh) as session:
        pub = session.declare_publisher(topics.metrics(cfg.run, "eval"))
        session.declare_subscriber(topics.weights(cfg.run), intake.inbox)
        token = session.liveliness().declare_token(topics.alive(cfg.run, "evaluator", "evaluator"))
        # The learner's queryable answers at once with its current weights (the initial ones at frame 0).
        for reply in session.get(topics.weights(cfg.run), timeout=2.0):
            if reply.ok is not None:
                intake.inbox(reply.ok)
        log.info("evaluator up: %s on %s, %d episodes each, every %d frames from %d",
                 "/".join(cfg.policies), ", ".join(cfg.subtasks), cfg.episodes, cfg.eval_every, backlog.mark)
        try:
            while not stop.is_set() and not backlog.over:
                item = intake.inbox.get(timeout=0.05)
                if item is not None and not backlog.final:
                    intake.take(*item)
                if lifted(len(backlog), backlog.final, child.lifted, cfg.max_behind) != child.lifted:
                    child = _reprioritised(child, cfg, backlog)
                payload = backlog.start()
                if payload is not None:
                    child.submit(payload)
                    t0 = time.monotonic()
                result = child.result() if backlog.busy is not None else None
                if result is not None:
                    w, (values, counts, cpu_s) = backlog.finish(), result
                    _record(runlog, pub, w, values, counts)
                    evaluations, cpu_total = evaluations + 1, cpu_total + cpu_s
                    log.info("frames %d (version %d): %s in %.1f s (%.1f CPU-s); %d waiting", w.frames, w.version,
                             "  ".join(f"{k.split('/', 2)[2]} {v:.3f}" for k, v in values.items() if "length" not in k),
                             time.monotonic() - t0, cpu_s, len(backlog))
                    intake.aside.forget(w.frames)
                child.check_alive()
        finally:
            child.close()
            runlog.close()
            token.undeclare()
            log.info("evaluator stopped after %d evaluations, %.1f CPU-s of episodes (%d rejected)", evaluations, cpu_total,
                     intake.rejections.total)
    return evaluations


def _reprioritised(child: _EvalProcess, cfg: EvalConfig, backlog: Backlog) -> _EvalProcess:
    """The evaluation process lowered to idle CPU, or lifted to this process's priority: in place, or where
    the system refuses that, a new process at this one's priority, the cut evaluation first in the queue."""
    if child.lifted:
        child.lower()
        log.info("evaluations caught up: back under %s", child.priority)
        return child
    why = "training is over" if backlog.final else "training leaves them too little idle CPU"
    log.info("%d evaluations waiting, %s: no longer under %s", len(backlog), why, child.priority)
    if child.lift():
        return child
    child.close(now=True)
    backlog.requeue()
    return _EvalProcess(cfg, lowered=False)


def eval_row(w: messages.Weights, values: dict[str, float], counts: dict[str, dict]) -> dict:
    """An evaluation's eval.jsonl row: frames, version, time, the eval/ values and the structured outcome counts."""
    return {"frames": w.frames, "version": w.version, "time": time.time(), **values, "outcomes": counts}


def metrics_of(row: dict) -> messages.Metrics:
    """The metrics message of an eval.jsonl row: every eval/ value, the outcome counts flat."""
    return messages.Metrics(source="eval", version=row["version"], frames=row["frames"], time=row["time"],
                            values={k: v for k, v in flat_row(row).items() if "/" in k})


def _record(runlog, pub, w: messages.Weights, values: dict[str, float], counts: dict[str, dict]) -> None:
    """An evaluation's row in eval.jsonl and eval.csv, and its metrics message on metrics/eval."""
    row = eval_row(w, values, counts)
    runlog.write(w.frames, row)
    pub.put(messages.encode(metrics_of(row)))


def _check_shapes(cfg: EvalConfig):
    """A weights check that loads into a throwaway model: names and shapes must be ours, and the environments."""
    from common.agent.policy import Policy
    from common.env.factory import check_same, record

    probe, env = Policy(cfg.model), record(cfg.env)

    def check(w: messages.Weights) -> None:
        check_same(env, w.env, "the learner's weights")
        probe.load(w)

    return check


def main(cfg: EvalConfig) -> None:
    """Process entry point (spawned by `tscl up --eval-every N`)."""
    from common.runtime.lifecycle import setup_process

    if cfg.nice:  # this process only relays (its starting imports are most of its CPU time)
        os.nice(cfg.nice)
    stop = setup_process("evaluator", threads=1)
    run(cfg, stop)
