"""The figures student-50m.toml's rule reports, per seed, recomputed from each run folder's eval.jsonl
and sweep_run.json: frames to 50%, 80% and 90% (sampled), the last five points, the mean of the points
from 18M to 20M frames (the intermediate statement), success at 10M, 20M and the last point (both
policies), the outcome counts at the last point, and the seconds and frames/s of the attempts.

    python results/student-50m/stage2_figures.py [OUT]    (OUT: results/student-50m by default)

Also reads a folder of another sweep with the same measurement (student-curricula,
student-room-entropy): their rule compares the mean of the points from 18M to 20M frames.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SUBTASK = "M3S3"
EVERY = 500_000


def points(run_dir: Path) -> list[dict]:
    rows = []
    for line in (run_dir / "eval.jsonl").read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue  # a line cut by a kill
    return sorted(rows, key=lambda r: r["frames"])


def at(rows: list[dict], frames: int, policy: str) -> float | None:
    """Success at the first point at or past `frames`."""
    hit = next((r for r in rows if r["frames"] >= frames), None)
    return None if hit is None else hit[f"eval/{SUBTASK}/success_{policy}"]


def first_past(rows: list[dict], threshold: float) -> int | None:
    return next((r["frames"] for r in rows if r[f"eval/{SUBTASK}/success_sampled"] >= threshold), None)


def mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def figures(run_dir: Path) -> dict:
    rows = points(run_dir)
    sampled = [r[f"eval/{SUBTASK}/success_sampled"] for r in rows]
    # A point is the first weights at or past its mark (every 500K frames): its mark is its frames rounded down.
    window = [r[f"eval/{SUBTASK}/success_sampled"] for r in rows if 18_000_000 <= r["frames"] // EVERY * EVERY <= 20_000_000]
    last = rows[-1]
    counts = last["outcomes"][SUBTASK]
    attempts = json.loads((run_dir / "sweep_run.json").read_text())["attempts"]
    seconds = sum(a["seconds"] or 0 for a in attempts)
    frames = max(a["frames"][1] or 0 for a in attempts)
    return {
        "run": run_dir.name, "points": len(rows), "last_frames": last["frames"],
        "frames_to": {f"{t:.0%}": first_past(rows, t) for t in (0.5, 0.8, 0.9)},
        "last5": mean(sampled[-5:]), "mean_18M_20M": mean(window) if len(window) == 5 else None,
        "at_10M": {p: at(rows, 10_000_000, p) for p in ("sampled", "greedy")},
        "at_20M": {p: at(rows, 20_000_000, p) for p in ("sampled", "greedy")},
        "at_last": {p: last[f"eval/{SUBTASK}/success_{p}"] for p in ("sampled", "greedy")},
        "outcomes_at_last": {p: {k: counts[p][k] for k in ("all", "target_room", "doors", "kind")} for p in ("sampled", "greedy")},
        "seconds": round(seconds), "fps": round(frames / seconds) if seconds else None,
    }


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/student-50m")
    for run_dir in sorted((out / "runs").iterdir()):
        if (run_dir / "eval.jsonl").exists():
            print(json.dumps(figures(run_dir), indent=1))
