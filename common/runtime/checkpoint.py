"""Atomic files: a checkpoint or a state file is either the old one or the new one, never half-written.

`DiskFaults` is how services save on a disk that may be full, read-only or unwritable: the
save fails without touching the previous file, one line is logged, and the next save retries.
"""

from __future__ import annotations

import io
import json
import logging
import os
import threading
from pathlib import Path
from typing import Any, Callable

import torch


def write_atomic(path: str | Path, data: bytes, sync: bool = True) -> None:
    """Write to a temp file in the same folder, fsync, then rename over `path` (POSIX rename is atomic).

    On failure (OSError naming `path`) the temp file is removed and `path` is untouched. With
    `sync` off the fsyncs are skipped (about 2 ms on this disk, 10x the rest): the file still
    survives a kill of the process, but a power cut may lose the latest writes.
    """
    path = Path(path)
    tmp = None
    try:
        # One writer per file (see remove_stale_temps), so a name per thread is enough; cheaper
        # than mkstemp's random name, and the teacher writes its state tens of times a second.
        name = path.parent / f".{path.name}.{os.getpid()}-{threading.get_ident()}.tmp"
        try:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        except FileNotFoundError:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        tmp = name
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if sync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
        if sync:
            dir_fd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)  # make the rename itself durable
            finally:
                os.close(dir_fd)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


def remove_stale_temps(path: str | Path) -> None:
    """Delete the temp files a kill in the middle of `write_atomic(path)` left; `dir/*` for every file of dir.

    Only the one process that writes `path` may call this, before its first save (another
    process's temp file may be in the middle of its rename).
    """
    path = Path(path)
    for tmp in path.parent.glob(f".{path.name}.*.tmp") if path.parent.is_dir() else []:
        tmp.unlink(missing_ok=True)


class DiskFaults:
    """Runs saves that may fail with OSError (ENOSPC, EROFS, EACCES, EIO, ...) without stopping the service.

    A failed save logs one error line naming the file and the error, then stays quiet for that
    file until a save of it succeeds again (one info line); `count` is every failed attempt, for
    the services' `counts/save_errors`.
    """

    def __init__(self, logger: logging.Logger):
        self.count = 0
        self._log = logger
        self._failing: dict[str, int] = {}  # path -> failed attempts in a row

    def attempt(self, path: str | Path, save: Callable[..., Any], *args: Any) -> bool:
        """Call `save(*args)`; True if it returned, False (logged and counted) if it raised OSError."""
        key = str(path)
        try:
            save(*args)
        except OSError as exc:
            self.count += 1
            self._failing[key] = self._failing.get(key, 0) + 1
            if self._failing[key] == 1:
                self._log.error("cannot write %s: %s; the file on disk is kept as it was, retrying at the next save",
                                exc.filename or key, exc.strerror or exc)
            return False
        failed = self._failing.pop(key, 0)
        if failed:
            self._log.info("wrote %s again after %d failed attempts", key, failed)
        return True


def save_torch(path: str | Path, state: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(state, buf)
    write_atomic(path, buf.getvalue())


def load_torch(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by save_torch; weights_only refuses arbitrary pickled objects."""
    return torch.load(Path(path), map_location="cpu", weights_only=True)


def save_json(path: str | Path, state: Any, sync: bool = True) -> None:
    write_atomic(path, json.dumps(state, indent=1, sort_keys=True).encode(), sync)


def load_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text())
