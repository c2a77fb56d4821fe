"""Key expressions (docs/architecture.md). Every key string of the protocol is built here and nowhere else."""

from __future__ import annotations

import re

PREFIX = "tscl"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def check_name(value: str, what: str) -> str:
    """A run, worker or service id: one key-expression chunk, no wildcards or slashes."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(
            f"{what} {value!r} is not a valid name: use 1-64 characters from A-Z a-z 0-9 _ . - "
            "starting with a letter or digit"
        )
    return value


def _root(run: str) -> str:
    return f"{PREFIX}/{check_name(run, 'run')}"


def _id(value: str, what: str) -> str:
    """A name chunk, or the `*` wildcard that matches every id."""
    return value if value == "*" else check_name(value, what)


def weights(run: str) -> str:
    return f"{_root(run)}/weights"


def trajectories(run: str, worker: str = "*") -> str:
    return f"{_root(run)}/trajectories/{_id(worker, 'worker')}"


def episodes(run: str, worker: str = "*") -> str:
    return f"{_root(run)}/episodes/{_id(worker, 'worker')}"


def assignment(run: str, worker: str = "*") -> str:
    return f"{_root(run)}/teacher/assignment/{_id(worker, 'worker')}"


def decisions(run: str) -> str:
    return f"{_root(run)}/teacher/decisions"


def metrics(run: str, source: str = "*") -> str:
    """`metrics/learner`, `metrics/eval`, ... ; `*` matches every source."""
    return f"{_root(run)}/metrics/{_id(source, 'metrics source')}"


def worker_metrics(run: str, worker: str = "*") -> str:
    """Each worker's own rates and rejection counts (kept apart from metrics/learner, which only the learner may publish)."""
    return f"{_root(run)}/metrics/worker/{_id(worker, 'worker')}"


def alive(run: str, role: str = "*", ident: str = "*") -> str:
    return f"{_root(run)}/alive/{_id(role, 'role')}/{_id(ident, 'id')}"


def alive_parts(key: str) -> tuple[str, str]:
    """(role, id) from a liveliness key `tscl/<run>/alive/<role>/<id>`."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[2] != "alive":
        raise ValueError(f"not a liveliness key: {key!r}")
    return parts[3], parts[4]


def last_chunk(key: str) -> str:
    """The publisher id at the end of `.../trajectories/<worker>` and the like."""
    return str(key).rsplit("/", 1)[-1]
