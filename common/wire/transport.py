"""zenoh plumbing shared by every service: one config builder, a bounded inbox, rejection counting.

Habits (DEVELOPERS.md): multicast scouting off, explicit endpoints, congestion control BLOCK
for trajectories and weights (DROP silently loses large messages), every session closed.
"""

from __future__ import annotations

import collections
import json
import logging
import re
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import zenoh

from common.wire import messages

log = logging.getLogger("tscl.transport")

MODES = ("router", "peer", "client")
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LOG_EVERY_S = 10.0
"""Longest rate of the log lines about bad input, per kind: a flood of it must not flood the logs."""


@dataclass(frozen=True, kw_only=True)
class ZenohOptions:
    """How a process joins the zenoh network."""

    mode: str = "client"
    """router (tscl up / tscl router), peer or client (the services)."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to, e.g. tcp/10.0.0.5:7447; none given: the config file's, else tcp/127.0.0.1:7447."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on; a router needs at least one."""
    config_file: str | None = None
    """A zenoh JSON5 config (TLS, authentication, access control); the options above override its endpoints."""
    connect_timeout_s: float = 30.0
    """How long opening a session waits for the first connection; later losses are retried forever."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode {self.mode!r} is not one of {', '.join(MODES)}")
        for ep in self.connect:
            _check_endpoint(ep, lowest_port=1)
        for ep in self.listen:
            _check_endpoint(ep, lowest_port=0)  # port 0: any free one
        if self.mode == "router" and not self.listen and self.config_file is None:
            raise ValueError("a router needs a --listen endpoint")
        if not self.connect_timeout_s > 0:
            raise ValueError(f"connect timeout must be > 0 seconds, got {self.connect_timeout_s}")
        if self.config_file is not None:  # read now: a bad file is one line at start, not a session that fails
            try:
                zenoh.Config.from_file(self.config_file)
            except (zenoh.ZError, OSError) as exc:
                detail = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", " ".join(str(exc).split()))  # not zenoh's source line
                raise ValueError(f"zenoh.config_file {self.config_file}: {detail[:300]}") from None


def _check_endpoint(ep: str, lowest_port: int) -> None:
    """PROTOCOL/HOST:PORT (a port in range), or unixsock-stream/PATH; ValueError naming the endpoint."""
    protocol, _, address = ep.partition("/")
    if protocol not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws") or not address:
        raise ValueError(f"endpoint {ep!r} is not of the form PROTOCOL/ADDRESS, e.g. {DEFAULT_ENDPOINT}")
    if protocol == "unixsock-stream":
        return
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    if not host or not port.isdigit() or not lowest_port <= int(port) <= 65535:
        raise ValueError(f"endpoint {ep!r} must end in HOST:PORT with a port in {lowest_port}..65535, e.g. {DEFAULT_ENDPOINT}")


def make_config(opts: ZenohOptions) -> zenoh.Config:
    cfg = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    cfg.insert_json5("mode", json.dumps(opts.mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    connect = opts.connect or (() if opts.config_file else (DEFAULT_ENDPOINT,))
    if connect and opts.mode != "router":
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if opts.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    # Wait for the router at start, then keep retrying after a loss instead of exiting.
    timeout_ms = int(opts.connect_timeout_s * 1000)
    cfg.insert_json5("connect/timeout_ms", json.dumps({"router": -1, "peer": timeout_ms, "client": timeout_ms}))
    cfg.insert_json5("connect/exit_on_failure", json.dumps({"router": False, "peer": False, "client": False}))
    cfg.insert_json5("connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}))
    return cfg


def open_session(opts: ZenohOptions) -> zenoh.Session:
    try:
        return zenoh.open(make_config(opts))
    except zenoh.ZError as exc:
        where = ", ".join(opts.listen if opts.mode == "router" else opts.connect or [DEFAULT_ENDPOINT]) or "(config file)"
        raise ConnectionError(f"cannot open a zenoh {opts.mode} session on {where}: {exc}") from None


def reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that blocks rather than drops when the network is congested."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


class Inbox:
    """A bounded queue between zenoh's callback thread and a service's own loop.

    The callback never blocks (a blocked zenoh thread stalls the session, which zenoh closes
    after 5 s); when full, the oldest item is dropped and counted. Payload sizes are checked
    here, before anything is decoded, and so is `accept` where given: a cheap look at each
    payload, on arrival, that decides whether it is queued at all.
    """

    def __init__(self, capacity: int, max_bytes: int, accept: Callable[[bytes], bool] | None = None):
        self.capacity = capacity
        self.max_bytes = max_bytes
        self.accept = accept
        self._items: collections.deque[tuple[str, bytes]] = collections.deque()
        self._cond = threading.Condition()
        self.dropped = 0
        self.oversized = 0
        self._warned = -LOG_EVERY_S

    def __call__(self, sample: zenoh.Sample) -> None:
        payload = sample.payload
        if len(payload) > self.max_bytes:
            with self._cond:
                self.oversized += 1
                loud = time.monotonic() - self._warned >= LOG_EVERY_S
                if loud:
                    self._warned = time.monotonic()
            if loud:
                log.warning("dropped a %d-byte payload on %s: over the %d-byte limit (%d oversized so far)", len(payload),
                            sample.key_expr, self.max_bytes, self.oversized)
            return
        item = (str(sample.key_expr), payload.to_bytes())
        if self.accept is not None and not self.accept(item[1]):
            return
        with self._cond:
            if len(self._items) >= self.capacity:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify()

    def get(self, timeout: float) -> tuple[str, bytes] | None:
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            return self._items.popleft() if self._items else None

    def drain(self) -> list[tuple[str, bytes]]:
        with self._cond:
            items = list(self._items)
            self._items.clear()
            return items

    def __len__(self) -> int:
        return len(self._items)


class Rejections:
    """Counts rejected wire input by kind and logs one line per kind at most every `every` seconds."""

    def __init__(self, logger: logging.Logger, every: float = LOG_EVERY_S):
        self.counts: collections.Counter[str] = collections.Counter()
        self._last: dict[str, float] = {}
        self._log = logger
        self._every = every

    def add(self, what: str, key: str, exc: Exception) -> None:
        self.counts[what] += 1
        now = time.monotonic()
        if now - self._last.get(what, -1e9) >= self._every:
            self._last[what] = now
            self._log.warning("rejected %s on %s: %s (%d rejected so far)", what, key, exc, self.counts[what])

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def decode_or_count(
    payload: bytes, key: str, kind: type[messages.Message], rejections: Rejections, check: Callable[[Any], None] | None = None
) -> Any:
    """Decode a payload, or count and log why not and return None. `check` adds service-level rules."""
    try:
        msg = messages.decode(payload, kind)
        if check is not None:
            check(msg)
        return msg
    except (messages.MessageError, ValueError) as exc:
        rejections.add(kind.kind, key, exc)
        return None


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A TCP endpoint on a port that is free now (for benchmarks and tests on loopback)."""
    import socket

    with socket.socket() as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"
