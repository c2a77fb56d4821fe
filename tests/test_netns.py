"""Training across network namespaces: traffic really crosses interfaces, and a cut link heals.

Namespace `r` holds the router, learner and teacher; namespaces `a` and `b` one worker each,
each joined to `r` by its own veth pair in a private /24 (10.250.x.0/24) that exists only inside
these namespaces (nothing is added to the host's own network). Processes run under
`ip netns exec NS python -m cli ...` and are killed by PID at teardown; the namespaces are
deleted in a finalizer. Needs root (or CAP_NET_ADMIN) and `ip`; skipped otherwise.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, Procs, wait_for

pytestmark = [pytest.mark.integration]

RUN = "ns"
PORT = 7447

RECORDER = """
import sys, time
from common.wire import topics
from common.wire.transport import ZenohOptions, open_session
endpoint, run, out = sys.argv[1:4]
log = open(out, "a", buffering=1)
with open_session(ZenohOptions(mode="client", connect=(endpoint,))) as s:
    s.declare_subscriber(topics.trajectories(run), lambda x: log.write(f"{time.time():.3f} {topics.last_chunk(x.key_expr)}\\n"))
    while True:
        time.sleep(1)
"""


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True, timeout=20)


class NsProcs(Procs):
    """conftest's Procs, with each command run inside a network namespace."""

    def start_in(self, ns: str, *args: str, name: str, module: tuple[str, ...] = ("-m", "cli")) -> subprocess.Popen:
        log = self.tmp / f"{name}-{len(self.procs)}.log"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *module, *args], cwd=ROOT, env=env,
                             stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append((p, log))
        return p


@pytest.fixture
def netns(request):
    """Three namespaces r, a, b; veth r<->a in 10.250.X.0/24 and r<->b in 10.250.X+1.0/24."""
    if shutil.which("ip") is None:
        pytest.skip("the `ip` tool (iproute2) is not installed")
    tag = f"{os.getpid() % 10000}{random.randrange(100):02d}"
    names = {k: f"tscl{tag}{k}" for k in "rab"}
    created: list[str] = []

    def cleanup():
        for ns in created:
            ip("netns", "del", ns, check=False)  # deleting a namespace deletes its veth ends too

    request.addfinalizer(cleanup)
    probe = ip("netns", "add", names["r"], check=False)
    if probe.returncode != 0:
        pytest.skip(f"network namespaces are not permitted here (ip netns add: {probe.stderr.strip()})")
    created.append(names["r"])
    for k in "ab":
        ip("netns", "add", names[k])
        created.append(names[k])
    for ns in names.values():
        ip("-n", ns, "link", "set", "lo", "up")
    x = random.randrange(1, 250, 2)
    addr = {}
    for k, subnet in (("a", x), ("b", x + 1)):
        r_end, w_end = f"v{tag}r{k}", f"v{tag}{k}"
        ip("-n", names["r"], "link", "add", r_end, "type", "veth", "peer", "name", w_end, "netns", names[k])
        ip("-n", names["r"], "addr", "add", f"10.250.{subnet}.1/24", "dev", r_end)
        ip("-n", names[k], "addr", "add", f"10.250.{subnet}.2/24", "dev", w_end)
        ip("-n", names["r"], "link", "set", r_end, "up")
        ip("-n", names[k], "link", "set", w_end, "up")
        addr[k] = (f"10.250.{subnet}.1", w_end)
    return names, addr


def metric_rows(run_dir: Path) -> int:
    path = run_dir / "learner_metrics.jsonl"
    return len([line for line in path.read_text().splitlines() if line.strip()]) if path.exists() else 0


def arrivals(path: Path, worker: str, since: float = 0.0) -> int:
    if not path.exists():
        return 0
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    return sum(1 for t, w in rows if w == worker and float(t) >= since)


@pytest.mark.timeout(360)
def test_workers_in_other_namespaces_train_and_reconnect_after_a_link_cut(netns, tmp_path):
    names, addr = netns
    procs = NsProcs(tmp_path)
    run_dir, seen = tmp_path / "run", tmp_path / "trajectories.txt"
    try:
        procs.start_in(names["r"], "router", "--listen", f"tcp/0.0.0.0:{PORT}", name="router")
        local = f"tcp/127.0.0.1:{PORT}"
        learner = procs.start_in(names["r"], "learner", "--connect", local, "--run", RUN, "--run-dir", str(run_dir),
                                 "--mode", "async", name="learner")
        procs.start_in(names["r"], "teacher", "--connect", local, "--run", RUN, "--run-dir", str(run_dir),
                       "--curriculum", "online", name="teacher")
        procs.start_in(names["r"], local, RUN, str(seen), name="recorder", module=("-c", RECORDER))
        workers = {k: procs.start_in(names[k], "worker", "--connect", f"tcp/{addr[k][0]}:{PORT}", "--run", RUN,
                                     "--id", f"w{k}", "--envs", "4", "--subtask", "M1S1", "--seed", str(i), name=f"w{k}")
                   for i, k in enumerate("ab")}

        def logs() -> str:
            return "\n".join(f"--- {n}\n{procs.log(p)[-1500:]}" for n, p in [("learner", learner), *workers.items()])

        try:
            # Both workers' trajectories cross their veth to the router and reach the learner.
            wait_for(lambda: arrivals(seen, "wa") and arrivals(seen, "wb"), 150, what="trajectories from both namespaces")
            wait_for(lambda: metric_rows(run_dir) >= 3, 90, what="learner metrics")
            rows = metric_rows(run_dir)
            wait_for(lambda: metric_rows(run_dir) > rows, 60, what="learner metrics to grow")

            # Cut a's link for longer than zenoh's 10 s lease: the session to its worker dies.
            ip("-n", names["a"], "link", "set", addr["a"][1], "down")
            time.sleep(3)  # what was in flight when the link went down has arrived by now
            cut = time.time()
            rows = metric_rows(run_dir)
            time.sleep(14)
            assert arrivals(seen, "wa", since=cut) == 0, "trajectories from a while its link was down"
            assert arrivals(seen, "wb", since=cut) > 0, "b stopped contributing while only a was cut"
            assert metric_rows(run_dir) > rows, "training stopped while one worker was cut off"

            ip("-n", names["a"], "link", "set", addr["a"][1], "up")
            healed = time.time()
            wait_for(lambda: arrivals(seen, "wa", since=healed) > 0, 90, what="worker a to reconnect and contribute again")
            rows = metric_rows(run_dir)
            wait_for(lambda: metric_rows(run_dir) > rows, 60, what="learner metrics to keep growing after the heal")
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n{logs()}") from None
        assert all(p.poll() is None for p in (learner, *workers.values())), logs()
    finally:
        procs.cleanup()
