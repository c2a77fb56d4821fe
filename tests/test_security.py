"""TLS, mutual TLS, user/password and access control with the configs in deploy/ (issue 5).

Certificates are made per test session by deploy/make-certs.sh into a temporary folder; the
deploy configs are copied there with their /etc/tscl paths pointed at it. Sessions are opened
with common.wire.transport (the path every service takes), the router in router mode on a free
loopback port.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest

from common.wire import topics
from common.wire.transport import ZenohOptions, open_session
from tests.conftest import ROOT, free_port, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

DEPLOY = ROOT / "deploy"
RUN = "sec"

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


def make_certs(out: Path, *sans: str) -> Path:
    subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), str(out), *sans], check=True, capture_output=True, timeout=60)
    return out


def materialize(name: str, certs: Path, out: Path, *, replace: dict[str, str] | None = None) -> Path:
    """deploy/<name>.json5 with /etc/tscl paths pointing at `certs` (and the credentials in deploy/)."""
    text = (DEPLOY / f"{name}.json5").read_text()
    text = text.replace("/etc/tscl/certs/", f"{certs}/").replace("/etc/tscl/credentials.txt", str(DEPLOY / "credentials.txt"))
    for old, new in (replace or {}).items():
        assert old in text, f"{old!r} not in deploy/{name}.json5"
        text = text.replace(old, new)
    path = out / f"{name}-{len(list(out.glob(name + '*')))}.json5"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    return make_certs(tmp_path_factory.mktemp("certs"))


@pytest.fixture
def tls_endpoint() -> str:
    return f"tls/127.0.0.1:{free_port()}"


def router(certs: Path, tmp_path: Path, endpoint: str, name: str = "router"):
    return open_session(ZenohOptions(mode="router", listen=(endpoint,), config_file=str(materialize(name, certs, tmp_path))))


def client(config: Path, endpoint: str, timeout_s: float = 3.0):
    return open_session(ZenohOptions(mode="client", connect=(endpoint,), config_file=str(config), connect_timeout_s=timeout_s))


REFUSED_S = 1.0
"""How long a client that must be refused tries (it fails by this timeout): a TLS client accepted on
loopback is in within about 0.1 s (the deploy-config test's four roles take 0.5 s)."""


def refused(config: Path, endpoint: str) -> None:
    with pytest.raises(ConnectionError):
        client(config, endpoint, REFUSED_S)


def role(name: str, certs: Path, tmp_path: Path, **replace: str) -> Path:
    return materialize(name, certs, tmp_path, replace=replace)


class Collect:
    def __init__(self):
        self.items: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()

    def __call__(self, sample) -> None:
        with self._lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def payloads(self) -> list[bytes]:
        with self._lock:
            return [p for _, p in self.items]


# --------------------------------------------------------------------------- authentication


@pytest.mark.parametrize("router_name", ["router", "router-mtls"])
def test_the_deploy_configs_connect_every_role(certs, tmp_path, tls_endpoint, router_name):
    with router(certs, tmp_path, tls_endpoint, router_name):
        for name in ("learner", "teacher", "worker", "monitor"):
            with client(role(name, certs, tmp_path), tls_endpoint) as s:
                assert s.info.routers_zid(), f"{name} has no router"


def test_mtls_refuses_a_client_certificate_from_another_ca(certs, tmp_path, tls_endpoint):
    rogue = role("worker", certs, tmp_path, **{f"{certs}/worker.key": f"{certs}/other-worker.key",
                                               f"{certs}/worker.pem": f"{certs}/other-worker.pem"})
    with router(certs, tmp_path, tls_endpoint, "router-mtls"):
        refused(rogue, tls_endpoint)
        with client(role("worker", certs, tmp_path), tls_endpoint):  # same password, right certificate: in
            pass


def test_mtls_refuses_a_client_without_a_certificate(certs, tmp_path, tls_endpoint):
    no_cert = role("worker", certs, tmp_path, **{"enable_mtls: true": "enable_mtls: false"})
    with router(certs, tmp_path, tls_endpoint, "router-mtls"):
        refused(no_cert, tls_endpoint)


def test_a_client_refuses_a_router_certified_by_another_ca(certs, tmp_path, tls_endpoint):
    wrong_ca = role("worker", certs, tmp_path, **{f"{certs}/ca.pem": f"{certs}/other-ca.pem"})
    with router(certs, tmp_path, tls_endpoint):
        refused(wrong_ca, tls_endpoint)


@pytest.mark.parametrize("password", ["wrong-password", None])
def test_a_wrong_or_missing_password_is_refused(certs, tmp_path, tls_endpoint, password):
    good = 'usrpwd: { user: "worker", password: "worker-change-me" }'
    bad = f'usrpwd: {{ user: "worker", password: "{password}" }}' if password else "usrpwd: {}"
    with router(certs, tmp_path, tls_endpoint):
        refused(role("worker", certs, tmp_path, **{good: bad}), tls_endpoint)


def test_another_roles_password_under_a_worker_name_is_refused(certs, tmp_path, tls_endpoint):
    swapped = role("worker", certs, tmp_path, **{'password: "worker-change-me"': 'password: "learner-change-me"'})
    with router(certs, tmp_path, tls_endpoint):
        refused(swapped, tls_endpoint)


# --------------------------------------------------------------------------- access control


@pytest.mark.parametrize("router_name", ["router", "router-mtls"])
def test_a_worker_cannot_publish_weights_but_its_trajectories_go_through(certs, tmp_path, tls_endpoint, router_name):
    with router(certs, tmp_path, tls_endpoint, router_name), \
            client(role("learner", certs, tmp_path), tls_endpoint) as learner, \
            client(role("worker", certs, tmp_path), tls_endpoint) as rogue, \
            client(role("worker", certs, tmp_path), tls_endpoint) as victim, \
            client(role("monitor", certs, tmp_path), tls_endpoint) as monitor, \
            client(role("monitor", certs, tmp_path), tls_endpoint) as watcher:
        trajectories, weights_at_victim, decisions_at_watcher, worker_metrics_at_watcher = Collect(), Collect(), Collect(), Collect()
        learner.declare_subscriber(topics.trajectories(RUN), trajectories)
        learner.declare_queryable(topics.weights(RUN), lambda q: q.reply(q.key_expr, b"learner-weights"))
        victim.declare_subscriber(topics.weights(RUN), weights_at_victim)
        watcher.declare_subscriber(topics.decisions(RUN), decisions_at_watcher)
        watcher.declare_subscriber(topics.worker_metrics(RUN), worker_metrics_at_watcher)
        time.sleep(0.5)  # let the declarations reach the router

        rogue_weights = rogue.declare_publisher(topics.weights(RUN))
        rogue_traj = rogue.declare_publisher(topics.trajectories(RUN, "rogue"))
        for i in range(5):
            rogue_weights.put(b"forged-weights")
            rogue.put(topics.weights(RUN), b"forged-weights")
            rogue.put(topics.decisions(RUN), b"forged-decision")
            rogue_traj.put(f"trajectory-{i}".encode())
            monitor.put(topics.decisions(RUN), b"monitor-decision")
        learner.put(topics.weights(RUN), b"learner-weights")  # after the forgeries: once it is in, they would be too
        victim.put(topics.worker_metrics(RUN, "victim"), b"worker-metrics")

        wait_for(lambda: len(trajectories.payloads()) == 5, 10, what="the worker's trajectories at the learner")
        wait_for(lambda: b"learner-weights" in weights_at_victim.payloads(), 10, what="the learner's weights at a worker")
        wait_for(lambda: worker_metrics_at_watcher.payloads(), 10, what="a worker's metrics at a monitor")
        replies = [r.ok.payload.to_bytes() for r in rogue.get(topics.weights(RUN), timeout=5) if r.ok is not None]
        time.sleep(0.5)
        assert trajectories.payloads() == [f"trajectory-{i}".encode() for i in range(5)]
        assert weights_at_victim.payloads() == [b"learner-weights"]
        assert decisions_at_watcher.payloads() == [], "workers and monitors may not publish decisions"
        assert replies == [b"learner-weights"], "the worker's weights query is answered by the learner"
        assert worker_metrics_at_watcher.payloads() == [b"worker-metrics"]


def test_the_teacher_assigns_and_a_worker_cannot_assign(certs, tmp_path, tls_endpoint):
    with router(certs, tmp_path, tls_endpoint), \
            client(role("teacher", certs, tmp_path), tls_endpoint) as teacher, \
            client(role("worker", certs, tmp_path), tls_endpoint) as w1, \
            client(role("worker", certs, tmp_path), tls_endpoint) as w2:
        at_w2, episodes = Collect(), Collect()
        w2.declare_subscriber(topics.assignment(RUN, "w2"), at_w2)
        teacher.declare_subscriber(topics.episodes(RUN), episodes)
        time.sleep(0.5)
        w1.put(topics.assignment(RUN, "w2"), b"from-a-worker")
        w1.put(topics.episodes(RUN, "w1"), b"episode")
        teacher.put(topics.assignment(RUN, "w2"), b"from-the-teacher")
        wait_for(lambda: at_w2.payloads(), 10, what="the teacher's assignment")
        wait_for(lambda: episodes.payloads(), 10, what="the worker's episode at the teacher")
        time.sleep(0.3)
        assert at_w2.payloads() == [b"from-the-teacher"]


def test_under_mtls_a_worker_certificate_with_the_learner_password_gets_no_learner_rights(certs, tmp_path, tls_endpoint):
    """router-mtls subjects need both the certificate CN and the user name to match."""
    worker_cert = {f"{certs}/learner.key": f"{certs}/worker.key", f"{certs}/learner.pem": f"{certs}/worker.pem"}
    with router(certs, tmp_path, tls_endpoint, "router-mtls"), \
            client(role("learner", certs, tmp_path, **worker_cert), tls_endpoint) as mixed, \
            client(role("worker", certs, tmp_path), tls_endpoint) as worker, \
            client(role("learner", certs, tmp_path), tls_endpoint) as learner:
        got = Collect()
        worker.declare_subscriber(topics.weights(RUN), got)
        time.sleep(0.5)
        mixed.put(topics.weights(RUN), b"mixed-weights")
        learner.put(topics.weights(RUN), b"learner-weights")
        wait_for(lambda: got.payloads(), 10, what="the learner's weights")
        time.sleep(0.3)
        assert got.payloads() == [b"learner-weights"]


# --------------------------------------------------------------------------- the services


def _metric_rows(run_dir: Path) -> int:
    path = run_dir / "learner_metrics.jsonl"
    return len([line for line in path.read_text().splitlines() if line.strip()]) if path.exists() else 0


@pytest.mark.timeout(240)
def test_learner_and_worker_train_through_the_tls_acl_router(procs, certs, tmp_path, tls_endpoint):
    run_dir = tmp_path / "run"
    procs.start("router", "--listen", tls_endpoint, "--zenoh-config", str(materialize("router", certs, tmp_path)), name="router")
    learner = procs.start("learner", "--connect", tls_endpoint, "--zenoh-config", str(role("learner", certs, tmp_path)),
                          "--run", RUN, "--run-dir", str(run_dir), "--mode", "async", name="learner")
    worker = procs.start("worker", "--connect", tls_endpoint, "--zenoh-config", str(role("worker", certs, tmp_path)),
                         "--run", RUN, "--id", "w0", "--envs", "4", "--subtask", "M1S1", name="worker")
    # A worker with a forged password never joins; training must not depend on it.
    procs.start("worker", "--connect", tls_endpoint, "--run", RUN, "--id", "intruder", "--envs", "2",
                "--zenoh-config", str(role("worker", certs, tmp_path, **{"worker-change-me": "guess"})), name="intruder")
    try:
        wait_for(lambda: _metric_rows(run_dir) >= 2, 150, what="learner metrics through the TLS+ACL router")
        rows = _metric_rows(run_dir)
        wait_for(lambda: _metric_rows(run_dir) > rows, 60, what="learner metrics to keep growing")
    except AssertionError:
        raise AssertionError(f"learner log:\n{procs.log(learner)[-3000:]}\nworker log:\n{procs.log(worker)[-3000:]}")
    last = json.loads((run_dir / "learner_metrics.jsonl").read_text().splitlines()[-1])
    assert last["frames"] > 0
    assert learner.poll() is None and worker.poll() is None
