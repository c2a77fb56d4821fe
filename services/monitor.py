"""`tscl monitor`: watch a run's teacher decisions, episodes, learner metrics and workers, live."""

from __future__ import annotations

import collections
import logging
import os
import sys
import threading

from common.runtime.cpu_split import cpu_shares
from common.wire import messages, topics
from common.wire.transport import Rejections, ZenohOptions, decode_or_count, open_session

log = logging.getLogger("tscl.monitor")

MAX_WORKERS_SHOWN = 256
"""Workers beyond this many are not tracked (a bound on what forged worker ids can make the monitor keep)."""


class View:
    """Per-subtask Q, probability, episodes and recent success, plus the latest decisions."""

    def __init__(self):
        self.lock = threading.Lock()
        self.q: dict[str, float] = {}
        self.probs: dict[str, float] = {}
        self.episodes: collections.Counter[str] = collections.Counter()
        self.recent: dict[str, collections.deque] = collections.defaultdict(lambda: collections.deque(maxlen=100))
        self.latest: collections.deque = collections.deque(maxlen=10)
        self.learner: messages.Metrics | None = None
        self.workers: dict[str, messages.Metrics] = {}  # worker id -> its latest metrics

    def decision(self, d: messages.Decision) -> None:
        with self.lock:
            self.q.update(d.q)
            self.probs = dict(d.probs)
            self.latest.appendleft(d)

    def episode(self, e: messages.Episode) -> None:
        with self.lock:
            self.episodes[e.subtask] += 1
            self.recent[e.subtask].append(e.success)

    def worker(self, m: messages.Metrics) -> None:
        with self.lock:
            if m.source in self.workers or len(self.workers) < MAX_WORKERS_SHOWN:
                self.workers[m.source] = m

    def render(self, run: str):
        from rich.console import Group
        from rich.table import Table

        with self.lock:
            subtasks = sorted(set(self.q) | set(self.probs) | set(self.episodes))
            table = Table(title=f"run {run}: curriculum")
            for col in ("subtask", "Q", "prob", "episodes", "success (last 100)"):
                table.add_column(col, justify="right")
            for s in subtasks:
                r = self.recent.get(s)
                table.add_row(s, f"{self.q[s]:+.4f}" if s in self.q else "-", f"{self.probs.get(s, 0.0):.2f}",
                              str(self.episodes[s]), f"{sum(r) / len(r):.0%}" if r else "-")
            latest = Table(title="latest decisions")
            for col in ("step", "worker", "env", "subtask", "reward", "frames"):
                latest.add_column(col, justify="right")
            for d in self.latest:
                latest.add_row(str(d.teacher_step), d.worker, str(d.env), d.subtask,
                               "-" if d.reward is None else f"{d.reward:+.4f}", f"{d.frames:,}")
            parts = [table, latest]
            if self.workers:
                parts.append(_workers_table(self.workers))
            if self.learner is not None:
                v = self.learner.values
                parts.append(f"learner: version {self.learner.version}, {self.learner.frames:,} frames, "
                             f"{v.get('charts/fps', 0):,.0f} frames/s, entropy {v.get('charts/entropy', 0):.3f}")
            return Group(*parts)


def _workers_table(workers: dict[str, messages.Metrics]):
    """Each worker's rate and where its CPU goes (its cumulative `cpu/*` metrics)."""
    from rich.table import Table

    table = Table(title="workers")
    for col in ("worker", "frames", "frames/s", "CPU-s / 1K frames", "collect", "transport", "rejected"):
        table.add_column(col, justify="right")
    for worker, m in sorted(workers.items()):
        v = m.values
        try:
            shares = cpu_shares(v)
            cpu = [f"{1e3 * v['cpu/process_s'] / m.frames:.3f}" if m.frames else "-",
                   f"{shares['collect']:.0%}", f"{shares['transport']:.0%}"]
        except (KeyError, ValueError):  # a worker that reports no CPU figures (yet)
            cpu = ["-", "-", "-"]
        table.add_row(worker, f"{m.frames:,}", f"{v.get('charts/fps', 0):,.0f}", *cpu, f"{v.get('counts/rejected', 0):,.0f}")
    return table


def run(run_name: str, opts: ZenohOptions, stop: threading.Event, as_json: bool = False) -> None:
    rejections = Rejections(log)
    view = View()

    def on_decision(sample) -> None:
        d = decode_or_count(sample.payload.to_bytes(), str(sample.key_expr), messages.Decision, rejections)
        if d is None:
            return
        if as_json:
            print(messages.json_line(d), end="", flush=True)
        view.decision(d)

    def on_episode(sample) -> None:
        e = decode_or_count(sample.payload.to_bytes(), str(sample.key_expr), messages.Episode, rejections)
        if e is not None:
            view.episode(e)

    def on_metrics(sample) -> None:
        m = decode_or_count(sample.payload.to_bytes(), str(sample.key_expr), messages.Metrics, rejections)
        if m is None:
            return
        key = str(sample.key_expr)
        if key == topics.metrics(run_name, "learner") and m.source == "learner":
            view.learner = m
        elif key == topics.worker_metrics(run_name, m.source):
            view.worker(m)

    with open_session(opts) as session:
        session.declare_subscriber(topics.decisions(run_name), on_decision)
        session.declare_subscriber(topics.episodes(run_name), on_episode)
        session.declare_subscriber(topics.metrics(run_name, "learner"), on_metrics)
        session.declare_subscriber(topics.worker_metrics(run_name, "*"), on_metrics)
        # Kept in a name: a dropped token is undeclared at once and the monitor would never be seen.
        token = session.liveliness().declare_token(topics.alive(run_name, "monitor", f"monitor-{os.getpid()}"))  # noqa: F841
        if as_json:
            stop.wait()
        else:
            from rich.console import Console
            from rich.live import Live

            with Live(view.render(run_name), console=Console(file=sys.stdout), refresh_per_second=2) as live:
                while not stop.wait(0.5):
                    live.update(view.render(run_name))
    if rejections.total:  # the monitor publishes no metrics: its count is the last line of its log
        log.warning("monitor stopped: %d payloads rejected", rejections.total)
