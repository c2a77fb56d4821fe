"""One process at a time per run folder: two `tscl up` training one folder would interleave
their checkpoints and metric rows, and each would resume from the other's.

The lock is an flock on `<folder>/.lock`, so the kernel drops it however its holder ends
(SIGKILL included) and a stale lock file never blocks a run. The file keeps the holder's pid
for the error message; it is not removed on exit, since removing it would race with the next
holder.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import Iterator

from common.runtime import run_folder


class FolderInUse(ValueError):
    """The run folder asked for is held by another live process."""


def _try_lock(folder: Path, kind: str = "run folder", option: str = "--run-dir") -> int:
    """An open descriptor of the folder's lock file, locked; FolderInUse if another process holds it
    (naming the folder as `kind`, and `option`, the way to give another)."""
    fd = os.open(Path(folder) / run_folder.LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise FolderInUse(f"{kind} {folder} is in use by another process (pid {holder}); "
                          f"stop it, or give another {option}") from None
    return fd


@contextlib.contextmanager
def hold_folder(folder: str | Path, kind: str = "run folder", option: str = "--run-dir") -> Iterator[None]:
    """Hold `folder` (created if missing) for the duration of the block; FolderInUse if another process holds it."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    fd = _try_lock(Path(folder), kind, option)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def held_by_another(folder: str | Path) -> str | None:
    """The error text if another process holds `folder` now, else None (a folder that does not exist is free)."""
    if not (Path(folder) / run_folder.LOCK).exists():
        return None
    try:
        os.close(_try_lock(Path(folder)))
    except FolderInUse as exc:
        return str(exc)
    return None
