"""`tscl sweep FILE`: settings of `tscl up` compared by time to skill (`tscl bench learn`'s runs).

The sweep file is TOML:

    [sweep]                       # how every setting is measured (BenchLearnConfig fields)
    tasks = ["M1S1:0.5,0.8"]
    seeds = 2
    max_frames = 800_000

    [base.a2c]                    # config tables every setting starts from (tscl up --config)
    lr = 1e-3

    [settings.adam.a2c]           # one setting: tables merged over the base
    optimizer = "adam"

Each (setting, task, seed) is one run, appended to `<out>/runs.jsonl` as soon as it ends with
the setting's config and its hash; a run already there with the same hash is not run again,
so the same command resumes a sweep, and a setting whose config changed is measured anew.
A run cut off mid-way is lost (it is measured again), so a sweep that spans sessions takes a
time box (`within` hours): a run that the longest run of its task so far says would not end
in it is left for the next command. `<out>/table.md` and `<out>/sweep.png` are rewritten after
every run.
"""

from __future__ import annotations

import hashlib
import json
import time
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path

from lab.bench_learn import BenchLearnConfig, measure, parse_task, reached_text, record, summarise

RUNS_NAME = "runs.jsonl"


@dataclass(frozen=True)
class Setting:
    name: str
    tables: dict
    """Config tables of this setting (the base merged in)."""

    @property
    def sha(self) -> str:
        return hashlib.sha256(json.dumps(self.tables, sort_keys=True).encode()).hexdigest()[:12]


def load_sweep(path: str | Path) -> tuple[BenchLearnConfig, list[Setting], dict]:
    """(measurement, settings in file order, the changes of each setting from the base) from a sweep file."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"sweep file {path}: {exc}") from None
    known = {f.name for f in fields(BenchLearnConfig)} - {"systems", "config"}
    options = data.get("sweep", {})
    unknown = set(options) - known
    if unknown:
        raise ValueError(f"[sweep] {', '.join(sorted(unknown))}: not known; known: {', '.join(sorted(known))}")
    bench = BenchLearnConfig(**{**options, "systems": ("up",)})
    base = data.get("base", {})
    settings, changes = [], {}
    for name, tables in data.get("settings", {}).items():
        merged = {t: dict(base.get(t, {})) for t in base}
        for t, values in tables.items():
            if not isinstance(values, dict):
                raise ValueError(f"settings.{name}.{t} must be a table of config values")
            merged.setdefault(t, {}).update(values)
        settings.append(Setting(name, merged))
        changes[name] = tables
    if not settings:
        raise ValueError(f"sweep file {path} has no [settings.NAME] table")
    return bench, settings, changes


def done_runs(out: Path) -> list[dict]:
    """The runs recorded in out/runs.jsonl (a line torn by a kill is not one)."""
    from common.runlog import whole_lines

    path = out / RUNS_NAME
    if not path.exists():
        return []
    return [json.loads(line) for line in whole_lines(path.read_bytes()) if line.strip()]


RUN_OVERHEAD_S = 60.0
"""What a run takes beyond its recorded seconds (to its last snapshot): start-up, the last evaluation."""


def expected_seconds(records: list[dict], subtask: str) -> float | None:
    """What a run on `subtask` may take: the longest one so far (a run stops early once every
    threshold is passed, so the longest is the one that went to the budget) and the overhead;
    None before any."""
    seconds = [r["seconds"] for r in records if r["subtask"] == subtask]
    return max(seconds) + RUN_OVERHEAD_S if seconds else None


def run(path: str | Path, out: str | Path, *, only: tuple[str, ...] = (), seeds: tuple[int, ...] = (),
        within: float | None = None, log=print, clock=time.monotonic) -> int:
    """Run every (setting, task, seed) not already in out/runs.jsonl, seed-major; returns how many
    are left (0: the sweep is complete), each line of progress through `log`.

    `only` and `seeds` narrow it to some settings and seeds (default: all, seeds 0..[sweep] seeds - 1);
    with `within` (hours), the runs that would end past it are left for the next command."""
    from common.config import dump_toml
    from common.runlog import cut_torn_tail

    if within is not None and not within > 0:
        raise ValueError(f"--within must be > 0 hours, got {within}")
    deadline = None if within is None else clock() + within * 3600
    bench, settings, changes = load_sweep(path)
    unknown = set(only) - {s.name for s in settings}
    if unknown:
        raise ValueError(f"--only: {', '.join(sorted(unknown))} not in the sweep (its settings: {', '.join(s.name for s in settings)})")
    out = Path(out)
    (out / "configs").mkdir(parents=True, exist_ok=True)
    if (out / RUNS_NAME).exists():
        cut_torn_tail(out / RUNS_NAME)  # the next run's line must not join a torn one
    have = {(r["setting"], r["subtask"], r["seed"], r["sha"]) for r in done_runs(out)}
    if any(s < 0 for s in seeds):
        raise ValueError(f"--seed must be >= 0, got {min(seeds)}")
    todo = [(seed, task, s) for seed in seeds or range(bench.seeds) for task in bench.tasks for s in settings
            if not (only and s.name not in only) and (s.name, parse_task(task)[0], seed, s.sha) not in have]
    for i, (seed, task, s) in enumerate(todo):
        expected = expected_seconds(done_runs(out), parse_task(task)[0])
        if deadline is not None and expected is not None and clock() + expected > deadline:
            log(f"not starting {s.name} {task} seed {seed}: a run may take {expected / 60:.0f} min, past the time box; "
                f"{len(todo) - i} run{'s' if len(todo) - i > 1 else ''} left, run the same command again to go on")
            return len(todo) - i
        log(f"run {i + 1} of {len(todo)}: {s.name} {task} seed {seed}"
            + ("" if expected is None else f", about {expected / 60:.0f} min"))
        config = out / "configs" / f"{s.name}.toml"
        config.write_text(dump_toml(s.tables))
        r = measure(replace(bench, config=str(config)), "up", task, seed)
        row = {"setting": s.name, "sha": s.sha, "changes": changes[s.name], "commit": _commit(), **record(r)}
        with open(out / RUNS_NAME, "a") as f:
            f.write(json.dumps(row) + "\n")
        log(f"{s.name} {row['subtask']} seed {seed}: {reached_text(row['reached'])}; {row['fps']:,.0f} frames/s")
        write_results(out, [x.name for x in settings])
    write_results(out, [x.name for x in settings])
    return 0


def _commit() -> str | None:
    """The git commit of the code measured, if it runs from a checkout."""
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=10).stdout.strip() or None
    except OSError:
        return None


def summary(records: list[dict], order: list[str]) -> list[dict]:
    """bench learn's summary per setting (in `order`), with each setting's change from the base."""
    changes = {r["setting"]: r["changes"] for r in records}
    return [{**row, "changes": changes[row["setting"]]} for row in summarise(records, "setting", order)]


def _changes_text(changes: dict) -> str:
    return "; ".join(f"{t}.{k} = {v}" for t, values in changes.items() for k, v in values.items()) or "(base)"


def write_results(out: Path, order: list[str]) -> None:
    """table.md and sweep.png from runs.jsonl."""
    records = done_runs(out)
    rows = summary(records, order)
    lines = ["| setting | change from the base | subtask | success | reached | frames (median) | seconds (median) | "
             "frames per seed | success at the end | frames/s | CPU-s / 1K frames |", "|" + " --- |" * 11]
    for r in rows:
        per_seed = ", ".join(f"{f // 1000:.0f}K" if f is not None else "-" for f in r["per_seed"])
        lines.append(f"| {r['setting']} | {_changes_text(r['changes'])} | {r['subtask']} | {r['threshold']:.0%} | "
                     f"{r['reached']}/{r['seeds']} | {_fmt(r['frames'], '{:,.0f}')} | {_fmt(r['seconds'], '{:.0f}')} | "
                     f"{per_seed} | {r['last_success']:.0%} | {r['fps']:,.0f} | {r['cpu_per_kframe']:.2f} |")
    (out / "table.md").write_text("\n".join(lines) + "\n\nA run that did not reach a threshold by its frame budget "
                                  "counts as slower than any that did (shown as -). Success at the end: the last "
                                  "evaluation's (at the budget, or where the run stopped once every threshold was "
                                  "passed). frames/s: frames over seconds from the start of `tscl up`, start-up included.\n")
    _plot(out, rows, order)


def _fmt(x, pattern: str) -> str:
    return "not reached" if x is None else pattern.format(x)


def _plot(out: Path, rows: list[dict], order: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["subtask"], r["threshold"]) for r in rows})
    if not panels:
        return
    names = [n for n in order if any(r["setting"] == n for r in rows)]
    from lab.plots import _frames_axis

    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 0.35 * len(names) + 1.5), squeeze=False, sharey=True)
    budget = max((f for r in rows for f in r["per_seed"] if f is not None), default=1)
    axes[0][0].invert_yaxis()  # the first setting on top (once: the y axis is shared)
    for ax, (subtask, t) in zip(axes[0], panels):
        for y, name in enumerate(names):
            r = next((r for r in rows if r["setting"] == name and r["subtask"] == subtask and r["threshold"] == t), None)
            if r is None:
                continue
            xs = [f if f is not None else budget * 1.05 for f in r["per_seed"]]
            ax.scatter(xs, [y] * len(xs), s=14, color=["C0" if f is not None else "C3" for f in r["per_seed"]])
            if r["frames"] is not None:
                ax.plot([r["frames"]] * 2, [y - 0.3, y + 0.3], color="k", lw=1.5)
        ax.set_title(f"{subtask}: frames to {t:.0%} held-out success", fontsize=9)
        ax.set_xlabel("learner frames (bar: median; red: not reached)", fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        _frames_axis(ax, int(budget * 1.1))
        ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "sweep.png", dpi=110)
    plt.close(fig)

