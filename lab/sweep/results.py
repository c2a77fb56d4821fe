"""A sweep's results: its runs (`runs.jsonl`), and the tables, curves and ranking written from them.

Each finished run is one line of `<out>/runs.jsonl`. After every run `table.md` and `sweep.png`
(frames and seconds to each threshold), `curves.md` and `curves.png` (success at each evaluation,
per setting) and, where the file has a `[rank]` table, `ranking.md` are rewritten from the runs
that the file's settings and options make now (older records stay in runs.jsonl); a resumable
sweep's `outcomes.md` says how each run's episodes ended at its latest evaluation, and its
`teachers.md` what each curriculum run trained on (lab.sweep.teachers).
"""

from __future__ import annotations

import json
from pathlib import Path

from lab.bench.time_to_skill import parse_task, summarise
from lab.sweep import figures, outcomes, ranking, teachers
from lab.sweep.config import Setting, SweepConfig, measure_sha

RUNS_NAME = "runs.jsonl"
RUNS_DIR = "runs"
"""A resumable sweep's run folders: <out>/runs/<setting>-<subtask>-s<seed>/."""
PART = "(part-trained)"
"""Appended to a setting's name in curves.md/curves.png for its runs not finished yet."""


RUN_OVERHEAD_S = 60.0
"""What a run takes beyond its recorded seconds (to its last snapshot): start-up, the last evaluation."""


def expected_seconds(records: list[dict], measure: str, sha: str, frames: int) -> float | None:
    """What training `frames` (a run's budget, or what a part-trained run has left) of setting `sha`
    measured as `measure` (measure_sha) may take: at the pace of its runs so far (a run that passed
    every threshold stopped early; the next seed may not), the slowest of them, or for a setting not
    yet run the slowest of any setting; and the overhead; None before any. Per setting, because
    settings differ by up to 6x in frames/s."""
    measured = [r for r in records if r.get("measure") == measure and r["frames"] > 0]
    paces = [r["seconds"] / r["frames"] for r in measured if r["sha"] == sha] or [r["seconds"] / r["frames"] for r in measured]
    return max(paces) * frames + RUN_OVERHEAD_S if paces else None


def run_id(setting: str, task: str, seed: int) -> str:
    return f"{setting}-{parse_task(task)[0]}-s{seed}"


def eval_rows(run_dir: Path) -> list[dict]:
    """The evaluator's rows, whole, in frame order (whatever keys they hold)."""
    from common.runtime import run_folder
    from common.runtime.runlog import whole_lines

    path = run_dir / run_folder.jsonl(run_folder.EVAL)
    if not path.exists():
        return []
    return sorted((json.loads(line) for line in whole_lines(path.read_bytes()) if line.strip()), key=lambda r: r["frames"])


def done_runs(out: Path) -> list[dict]:
    """The runs recorded in out/runs.jsonl (a line torn by a kill is not one)."""
    from common.runtime.runlog import whole_lines

    path = out / RUNS_NAME
    if not path.exists():
        return []
    return [json.loads(line) for line in whole_lines(path.read_bytes()) if line.strip()]


def current_runs(records: list[dict], bench: SweepConfig, settings: list[Setting]) -> list[dict]:
    """The records of the file's settings as they are now, measured as the file says now."""
    now = {(s.name, s.sha) for s in settings}
    measures = {measure_sha(bench, task) for task in bench.tasks}
    return [r for r in records if (r["setting"], r["sha"]) in now and r.get("measure") in measures]


def commit() -> str | None:
    """The git commit of the code measured, if it runs from a checkout."""
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def summary(records: list[dict], order: list[str]) -> list[dict]:
    """bench learn's summary per setting (in `order`), with each setting's change from the base."""
    changes = {r["setting"]: r["changes"] for r in records}
    return [{**row, "changes": changes[row["setting"]]} for row in summarise(records, "setting", order)]


def _changes_text(changes: dict) -> str:
    return "; ".join(f"{t}.{k} = {v}" for t, values in changes.items() for k, v in values.items()) or "(base)"


def write_results(out: Path, bench: SweepConfig, settings: list[Setting], rule: ranking.Rule | None = None,
                  part_trained: list[dict] = ()) -> None:
    """table.md, sweep.png (frames to each threshold), curves.md and curves.png (success per
    evaluation), and with a rule ranking.md, from the runs of runs.jsonl that the file's settings
    and options make now (older records stay in runs.jsonl); each file replaced whole. The curves
    also show `part_trained` runs (lab.sweep.resumable.part_trained: named as such), each after its setting."""
    from common.runtime.checkpoint import write_atomic

    order = [s.name for s in settings]
    records = current_runs(done_runs(out), bench, settings)
    rows = summary(records, order)
    lines = ["| setting | change from the base | subtask | success | reached | frames (median) | seconds (median) | "
             "training episodes (median) | frames per seed | success at the end | frames/s | CPU-s / 1K frames |",
             "|" + " --- |" * 12]
    for r in rows:
        per_seed = ", ".join(f"{f // 1000:.0f}K" if f is not None else "-" for f in r["per_seed"])
        episodes = _fmt(r["episodes"], "{:,.0f}") if "episodes" in r else "-"
        lines.append(f"| {r['setting']} | {_changes_text(r['changes'])} | {r['subtask']} | {r['threshold']:.0%} | "
                     f"{r['reached']}/{r['seeds']} | {_fmt(r['frames'], '{:,.0f}')} | {_fmt(r['seconds'], '{:.0f}')} | "
                     f"{episodes} | {per_seed} | {r['last_success']:.0%} | {r['fps']:,.0f} | {r['cpu_per_kframe']:.2f} |")
    text = ("\n".join(lines) + f"\n\nEach run up to {bench.max_frames:,} frames, evaluated every {bench.eval_every:,} "
            f"on {bench.episodes} held-out episodes; frames per seed in seed order. A run that did not reach a "
            "threshold by its frame budget counts as slower than any that did (shown as -). Success at the end: the "
            "last evaluation's (at the budget, or where the run stopped once every threshold was passed). frames/s: "
            "frames over seconds from the start of `tscl up`, start-up included. Training episodes: the learner's "
            "`counts/episodes_trained` at the weights of that evaluation (a resumable sweep's runs; - where not counted).\n")
    write_atomic(out / "table.md", text.encode(), sync=False)
    runs_curves = curves(records + list(part_trained), [n for s in order for n in (s, f"{s} {PART}")], bench.eval_every)
    write_atomic(out / "curves.md", curves_markdown(runs_curves, bench).encode(), sync=False)
    if rule is not None:
        write_atomic(out / "ranking.md", ranking.markdown(records, order, rule, bench.seeds).encode(), sync=False)
    if bench.resumable:  # its runs keep their folders, and so their evaluations' outcomes
        folders = [(run_id(s.name, t, seed), parse_task(t)[0]) for seed in range(bench.seeds) for t in bench.tasks for s in settings]
        outcomes.write(out, [(name, subtask, eval_rows(out / RUNS_DIR / name)) for name, subtask in folders])
        teachers.write(out, [out / RUNS_DIR / name for name, _ in folders])
    for name, png in (("sweep.png", figures.thresholds_figure(rows, order, bench.max_frames)),
                      ("curves.png", figures.curves_figure(runs_curves, bench.max_frames))):
        if png is not None:
            write_atomic(out / name, png, sync=False)


def curves(records: list[dict], order: list[str], eval_every: int) -> list[dict]:
    """Per (subtask, setting in `order`): held-out success at each evaluation, one {frames: success}
    per seed in seed order (a run that passed every threshold stopped there, so it has fewer). The
    frames are the evaluation's point, a multiple of `eval_every`: its snapshot is of the first
    update past it, a little later for a setting with bigger rounds."""
    out = []
    for subtask in sorted({r["subtask"] for r in records}):
        for name in order:
            mine = sorted((r for r in records if r["setting"] == name and r["subtask"] == subtask), key=lambda r: r["seed"])
            if mine:
                out.append({"setting": name, "subtask": subtask, "seeds": [r["seed"] for r in mine],
                            "points": [{f // eval_every * eval_every: success for f, _, success in r["evals"]}
                                       for r in mine]})
    return out


CURVE_COLUMNS = 10
"""Evaluation points shown per row of curves.md (evenly spaced, the last one included)."""


def curves_markdown(per_setting: list[dict], bench: SweepConfig) -> str:
    """curves.md: per subtask, each setting's mean held-out success over its seeds at evenly spaced
    evaluations; each seed's, in seed order, where some of its runs had stopped."""
    from lab.analysis.suite_data import short_frames

    text = [f"Held-out success (sampled policy, {bench.episodes} episodes an evaluation), mean over the seeds "
            "of each setting; where a run had stopped (once it has passed every threshold), each seed's in seed "
            "order, the stopped ones as \"stopped\" (a mean of the others would look like a fall).", ""]
    for subtask in dict.fromkeys(c["subtask"] for c in per_setting):
        mine = [c for c in per_setting if c["subtask"] == subtask]
        frames = sorted({f for c in mine for p in c["points"] for f in p})
        step = -(-len(frames) // CURVE_COLUMNS)
        shown = frames[::-1][::step][::-1]  # evenly spaced, ending at the last
        text += [f"**{subtask}**", "", "| setting | seeds | " + " | ".join(short_frames(f) for f in shown)
                 + f" | last {LAST_POINTS} (mean) |", "|" + " --- |" * (len(shown) + 3)]
        for c in mine:
            cells = []
            for f in shown:
                got = [p.get(f) for p in c["points"]]
                if None not in got:
                    cells.append(f"{sum(got) / len(got):.1%}")
                else:
                    cells.append(" / ".join("stopped" if g is None else f"{g:.1%}" for g in got))
            last = last_points_mean(c["points"], frames[-LAST_POINTS:])
            cells.append("-" if last is None else f"{last:.1%}")
            text.append(f"| {c['setting']} | {len(c['seeds'])} | " + " | ".join(cells) + " |")
        text.append("")
    text.append(f"Last {LAST_POINTS} (mean): the mean over seeds and over the last {LAST_POINTS} evaluation points of "
                "the subtask (\"-\" where a run stopped before one of them).")
    return "\n".join(text)


LAST_POINTS = 5
"""Evaluation points averaged at the end of a curve: one point is a noisy 200-episode estimate."""


def last_points_mean(points: list[dict[int, float]], frames: list[int]) -> float | None:
    """Mean success over the seeds' `points` ({frames: success}) at `frames`; None if a seed lacks one."""
    got = [p.get(f) for p in points for f in frames]
    return None if not got or None in got else sum(got) / len(got)


def _fmt(x, pattern: str) -> str:
    return "not reached" if x is None else pattern.format(x)
