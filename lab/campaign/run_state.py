"""A run folder's state as `tscl experiment` and a resumable sweep read it: trained, finally evaluated,
how far (the learner's rows too), and what a fresh start of it clears."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from common.runtime import run_folder
from common.runtime.runlog import whole_lines


def finished(run_dir: Path, budget: int) -> bool:
    """A run is done when tscl up wrote its summary.json, the learner reached the budget and
    the budget's evaluation is in eval.csv.

    The frames come from the summary, or from the learner's metrics where the summary saw none
    (a run stopped after the learner finished but before the summary: the resumed learner has
    nothing left to train and publishes no metrics). A run whose last evaluations were cut
    short is resumed like any other: the evaluator takes them from eval_pending/.
    """
    from services.evaluator import last_evaluated

    try:
        frames = json.loads((run_dir / run_folder.SUMMARY).read_text()).get("frames", 0)
    except (OSError, ValueError, AttributeError):
        return False
    return (frames >= budget or frames_so_far(run_dir) >= budget) and (last_evaluated(run_dir) or 0) >= budget


def learner_rows(path: Path, since: float) -> list[tuple[float, int]]:
    """(time, frames) of a learner_metrics.csv's rows (or of a .csv.gz: a finished sweep run's) from
    `since` on (rows cut by a kill are skipped)."""
    return [(t, frames) for t, frames in _columns(path, ("time", "frames"), (float, _count)) if t >= since]


def learner_episodes(path: Path) -> list[tuple[int, int]]:
    """(frames, counts/episodes_trained) of the learner rows that have the count (none in a run from
    before the learner counted its training episodes), as learner_rows reads them."""
    return _columns(path, ("frames", "counts/episodes_trained"), (_count, _count))


def _count(text: str) -> int:
    return int(float(text))


def _columns(path: Path, names: tuple[str, ...], types: tuple) -> list[tuple]:
    """The `names` columns of a learner_metrics.csv (or .csv.gz) as `types`, rows lacking one skipped."""
    import gzip

    out = []
    with (gzip.open(path, "rt", newline="") if path.name.endswith(".gz") else path.open(newline="")) as f:
        for row in csv.DictReader(f):
            try:
                out.append(tuple(kind(row[name]) for name, kind in zip(names, types)))
            except (KeyError, TypeError, ValueError):  # a column the file lacks, a row cut by a kill, an empty cell
                continue
    return out


def final_evaluated(run_dir: Path, episodes: int) -> bool:
    """final_eval.json holds every subtask and policy on `episodes` episodes (or none are wanted)."""
    if episodes == 0:
        return True
    try:
        results = json.loads((run_dir / run_folder.FINAL_EVAL).read_text())["results"]
        return all(r["episodes"] == episodes for by_policy in results.values() for r in by_policy.values())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def frames_so_far(run_dir: Path) -> int:
    """Learner frames from the last line of the learner's rows (0 if none yet): its JSONL log, or on a
    fresh clone, where only the CSV of the same rows is committed, the CSV's (gzipped or not)."""
    path = run_dir / run_folder.jsonl(run_folder.LEARNER_METRICS)
    if not path.exists():
        table = run_dir / run_folder.csv(run_folder.LEARNER_METRICS)
        table = table if table.exists() else table.with_name(table.name + ".gz")
        rows = _columns(table, ("frames",), (_count,)) if table.exists() else []
        return max(rows)[0] if rows else 0  # frames only grow: a row torn by a kill reads as fewer
    try:
        with path.open("rb") as f:
            f.seek(max(0, path.stat().st_size - 4096))
            lines = whole_lines(f.read())
        return int(json.loads(lines[-1])["frames"]) if lines else 0
    except (OSError, ValueError, KeyError, IndexError):
        return 0


KEPT_ON_RESTART = (run_folder.EXPERIMENT, run_folder.UP_LOG, run_folder.RUN_CONFIG)
"""What a run started afresh keeps of its folder: what it is, and the log of every attempt."""


def clear_attempt(run_dir: Path) -> bool:
    """Remove what an earlier attempt of a run left (rows, decisions, teacher state, summary,
    pending weights, events), so that a run started afresh (it has no checkpoint to resume:
    killed before its first one, or a clone without checkpoints) does not append to another
    attempt's files; True if there was anything."""
    stale = [p for p in run_dir.iterdir() if p.name not in KEPT_ON_RESTART]
    for path in stale:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    return bool(stale)


LOGS = (run_folder.UP_LOG, run_folder.FINAL_EVAL_LOG)
"""A run's logs, gzipped once it is finished and finally evaluated (a clone stays small)."""


def compress_logs(run_dir: Path, names: tuple[str, ...] = LOGS, keep: bool = False) -> None:
    """Replace each file of `names` (paths in `run_dir`) by `<name>.gz` (whole or not at all); with
    `keep`, write the copy beside the file instead (a log the run still appends to)."""
    import gzip

    from common.runtime.checkpoint import write_atomic

    for name in names:
        path = run_dir / name
        if path.exists():
            write_atomic(run_dir / f"{name}.gz", gzip.compress(path.read_bytes(), mtime=0))
            if not keep:
                path.unlink()


def unpack_logs(run_dir: Path) -> None:
    """Undo compress_logs for every `<name>.gz` of `run_dir` and its logs/: a finished run that trains on
    appends to them again."""
    for copy in [*run_dir.glob("*.gz"), *(run_dir / run_folder.LOGS).glob("*.gz")]:
        name = str(copy.relative_to(run_dir))[:-len(".gz")]
        if restore_log(run_dir, name) or (run_dir / name).exists():
            copy.unlink()


def restore_log(run_dir: Path, name: str) -> bool:
    """Write `name` back from `<name>.gz` where only the copy is there (a clone: the log itself is
    not committed); True if it did."""
    import gzip

    from common.runtime.checkpoint import write_atomic

    path, copy = run_dir / name, run_dir / f"{name}.gz"
    if path.exists() or not copy.exists():
        return False
    write_atomic(path, gzip.decompress(copy.read_bytes()))
    return True


def start_tscl(args: list[str], log_path: Path) -> subprocess.Popen:
    """A `tscl` command as a child that stops if this process is killed (it would train on, holding
    its run folder), its output appended to `log_path`."""
    from common.runtime.lifecycle import STOP_WITH_PARENT_ENV

    with open(log_path, "a") as out:
        return subprocess.Popen([sys.executable, "-m", "cli", *args], stdout=out, stderr=subprocess.STDOUT,
                                env=dict(os.environ, PYTHONUNBUFFERED="1", **{STOP_WITH_PARENT_ENV: "1"}))
