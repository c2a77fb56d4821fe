"""A state file and the append-only log of what it published, consistent across SIGKILL and full disks.

The state file is the commit record. `commit(state, rows)` saves, atomically, the state
together with the rows and the size the log will have once they are appended; only then are
the rows appended to the log, and only a successful commit lets the caller publish them. So a
process killed at any point leaves either the previous commit (the rows were neither logged
nor published) or the new one, and `open` brings the log to exactly the committed size: a
torn last line is cut off, committed rows that had not reached the log are appended. The log
then holds every published row once, in order, and the state loaded is the one that made the
log's last row: nothing published is ever published again with another content.

A commit that fails (disk full, read-only) changes nothing on disk; the caller keeps its rows
unpublished and commits them again later. Rows committed but not appended (the state was
saved, the log append failed) go into the next commit, which appends them first.
"""

from __future__ import annotations

import json
from pathlib import Path

from common.runtime.checkpoint import DiskFaults, load_json, remove_stale_temps, write_atomic
from common.runtime.runlog import LineFile

LOG_KEY = "log"
"""Key of the commit's own record in the state file: {"size": bytes, "rows": [line, ...]}."""


class Journal:
    def __init__(self, state_path: Path, log_path: Path, faults: DiskFaults):
        self.state_path = Path(state_path)
        self.faults = faults
        remove_stale_temps(self.state_path)  # a kill mid-commit leaves one
        self.log = LineFile(log_path)  # a torn last line is cut here
        self._unlogged: list[str] = []  # committed lines not yet in the log

    def open(self, resume: bool) -> dict | None:
        """The committed state, with the log made to match it (None if not resuming or none saved).

        ValueError if the log and the state cannot belong together (the log is ahead of the
        state, or shorter than it was when the state was committed): a run folder assembled
        from two runs, which no kill or disk fault produces.
        """
        if not resume or not self.state_path.exists():
            return None
        state = load_json(self.state_path)
        # A state file from before journalling has no record: its log is taken as it is.
        record = state.pop(LOG_KEY, {"size": self.log.size, "rows": []})
        end, rows = int(record["size"]), [str(r) for r in record["rows"]]
        start = end - sum(len(r.encode()) for r in rows)
        if not start <= self.log.size <= end:
            raise ValueError(f"{self.log.path} has {self.log.size} bytes but {self.state_path} was committed when it had "
                             f"{start} to {end}: they are not from the same run")
        if self.log.size < end:
            self.log.truncate(start)  # the committed rows are appended again, whole
            self._unlogged = rows
            self._append_unlogged()
        return state

    def commit(self, state: dict, rows: list[str]) -> bool:
        """Save `state` with `rows` (JSON lines ending in a newline), then log them; False if nothing was committed."""
        lines = self._unlogged + rows
        record = {"size": self.log.size + sum(len(r.encode()) for r in lines), "rows": lines}
        # Not fsynced: a commit happens per batch of decisions, and what it guards against is a kill.
        # Compact: it is written tens of times a second.
        data = json.dumps({**state, LOG_KEY: record}, separators=(",", ":")).encode()
        if not self.faults.attempt(self.state_path, write_atomic, self.state_path, data, False):
            return False
        self._unlogged = lines
        self._append_unlogged()
        return True

    def _append_unlogged(self) -> None:
        if self.faults.attempt(self.log.path, self.log.append, "".join(self._unlogged).encode()):
            self._unlogged = []

    def close(self) -> None:
        self.log.close()
