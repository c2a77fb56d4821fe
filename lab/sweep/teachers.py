"""teachers.md: what a resumable sweep's curriculum runs trained on, from each run's teacher decisions.

Per run and subtask: the share of the teacher's decisions, and the learner's frames at its first
and last decision. For a manual curriculum the first decisions are where it moved on; for a teacher
the shares are its choices. Read from the run folder's teacher_decisions.jsonl, or from its gzipped
copy (lab.sweep.resumable keeps one); a line cut by a kill is skipped.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from common.runtime import run_folder


def decisions(run_dir: Path) -> list[tuple[str, int]] | None:
    """(subtask, learner frames) of every decision in order; None if the run has no decisions log."""
    path, copy = run_dir / run_folder.TEACHER_DECISIONS, run_dir / f"{run_folder.TEACHER_DECISIONS}.gz"
    if path.exists():
        text = path.read_text()
    elif copy.exists():
        text = gzip.decompress(copy.read_bytes()).decode()
    else:
        return None
    out = []
    for line in text.splitlines():
        try:
            d = json.loads(line)
            out.append((str(d["subtask"]), int(d["frames"])))
        except (ValueError, KeyError, TypeError):
            continue
    return out


def per_subtask(rows: list[tuple[str, int]]) -> list[dict]:
    """Per subtask, in the order of its first decision: decisions, their share, first and last frames."""
    per: dict[str, dict] = {}
    for subtask, frames in rows:
        s = per.setdefault(subtask, {"subtask": subtask, "decisions": 0, "first": frames, "last": frames})
        s["decisions"] += 1
        s["last"] = max(s["last"], frames)
    for s in per.values():
        s["share"] = s["decisions"] / len(rows)
    return list(per.values())


def markdown(runs: list[tuple[str, list[tuple[str, int]]]]) -> str:
    lines = ["| run | subtask | decisions | share | first at (frames) | last at (frames) |", "|" + " --- |" * 6]
    for name, rows in runs:
        for s in per_subtask(rows):
            lines.append(f"| {name} | {s['subtask']} | {s['decisions']:,} | {s['share']:.1%} | {s['first']:,} | {s['last']:,} |")
    return ("\n".join(lines) + "\n\nEach curriculum run's teacher decisions so far (teacher_decisions.jsonl, or its "
            ".gz copy, in the run folder): per subtask, the share of all decisions and the learner's frames at the first "
            "and the last. A manual curriculum moved on to a subtask at its first decision.\n")


def write(out: Path, run_dirs: list[Path]) -> None:
    """teachers.md over the runs of `run_dirs` that have decisions; nothing if none has."""
    from common.runtime.checkpoint import write_atomic

    runs = [(d.name, rows) for d in run_dirs if (rows := decisions(d))]
    if runs:
        write_atomic(Path(out) / "teachers.md", markdown(runs).encode(), sync=False)
