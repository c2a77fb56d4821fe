"""`tscl plot DIR`: learning curves like the paper's figs. 4-7 and a results table per suite.

Reads what `tscl experiment` leaves (`<suite>/suite.json`, and per run eval.csv,
experiment.json and, for teachers, teacher_decisions.jsonl or the teacher_shares.csv made from
it) and writes, next to suite.json:

- `<suite>_curves.png`: held-out target-task success and return against learner frames,
  sampled and greedy policy, mean and 95% t band over seeds, a dashed vertical line where
  target training begins (per condition, in its colour), and under it each manual schedule
  as coloured subtask segments (target in black).
- `<suite>_segments.png` (suites with manual curricula, fig. 5 style): one panel per
  condition, its mean success curve coloured by the subtask being trained, the baseline in grey.
- `<suite>_teacher.png` (suites with teachers): per teacher, the share of decisions that chose
  each subtask in each frame bin, pooled over seeds.
- `<suite>_results.md`: final success, AUC, frames to 25% and 50% success and the final
  checkpoint's success (final_eval.json, many more episodes) with 95% intervals, the
  differences from the baseline (Welch's t-test, paired by seed, Holm's correction; lab.stats),
  the paper's findings judged by the suite's analysis plan (lab.findings), the final checkpoint's success on every
  subtask (what each curriculum learnt on the way) and, for teachers, their choices over time.

The statistics are those of `lab.stats` and `lab.findings`; this module reads files and draws.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from common.runtime import run_folder
from common.runtime.runlog import whole_lines
from lab import analysis_plan, stats
from lab.findings import findings_markdown, judge, side_name

THRESHOLDS = (0.25, 0.5)
SUBTASK_ORDER = ("M1S1", "M2S1", "M3S1", "M1S2", "M2S2", "M3S2", "M1S3", "M2S3", "M3S3")


def read_eval(run_dir: Path) -> dict[str, np.ndarray] | None:
    """eval.csv as arrays sorted by frames (a frame evaluated twice after a resume keeps its last row)."""
    path = Path(run_dir) / run_folder.csv(run_folder.EVAL)
    if not path.exists():
        return None
    lines = [line.decode() for line in whole_lines(path.read_bytes())]  # a live run's evaluator may be writing
    rows = {int(float(r["frames"])): r for r in csv.DictReader(lines) if r.get("frames")}
    if not rows:
        return None
    frames = sorted(rows)
    cols = [c for c in rows[frames[0]] if c != "frames"]
    out = {"frames": np.array(frames, float)}
    for c in cols:
        out[c] = np.array([float(rows[fr][c]) if rows[fr].get(c) not in (None, "") else math.nan for fr in frames])
    return out


"""Per run of a teacher, its decisions per subtask in each of SHARE_BINS frame bins: what the
teacher figure needs, small enough to commit (the decisions log is about 19 MB a 5M-frame run)."""
SHARE_BINS = 100


def is_teacher(condition: dict) -> bool:
    return condition["curriculum"]["name"] not in ("target", "manual")


def decision_counts(run_dir: Path, budget: int) -> np.ndarray:
    """Decisions per subtask (rows, SUBTASK_ORDER) and frame bin (SHARE_BINS columns over [0, budget]).

    From teacher_decisions.jsonl when the run folder has it (a line cut by a kill is skipped),
    written to teacher_shares.csv on the way; else from teacher_shares.csv (a clone, where the
    logs are not committed); zeros if neither exists.
    """
    from common.runtime.checkpoint import write_atomic

    run_dir = Path(run_dir)
    counts = np.zeros((len(SUBTASK_ORDER), SHARE_BINS), np.int64)
    edges = np.linspace(0, budget, SHARE_BINS + 1)
    log_path, shares_path = run_dir / run_folder.TEACHER_DECISIONS, run_dir / run_folder.TEACHER_SHARES
    if log_path.exists():
        with log_path.open() as f:
            for line in f:
                try:
                    d = json.loads(line)
                except ValueError:
                    continue
                if d.get("subtask") in SUBTASK_ORDER:
                    b = min(int(np.searchsorted(edges, d["frames"], side="right")) - 1, SHARE_BINS - 1)
                    counts[SUBTASK_ORDER.index(d["subtask"]), b] += 1
        rows = ["frames_from,frames_to," + ",".join(SUBTASK_ORDER)]
        rows += [f"{int(edges[b])},{int(edges[b + 1])}," + ",".join(str(int(n)) for n in counts[:, b]) for b in range(SHARE_BINS)]
        write_atomic(shares_path, ("\n".join(rows) + "\n").encode(), sync=False)
    elif shares_path.exists():
        with shares_path.open(newline="") as f:
            for b, row in enumerate(csv.DictReader(f)):
                if b < SHARE_BINS:
                    counts[:, b] = [int(row[s]) for s in SUBTASK_ORDER]
    return counts


def read_final(run_dir: Path) -> dict | None:
    """final_eval.json's results ({subtask: {greedy|sample: {success_rate, ...}}}), None if absent or unreadable."""
    try:
        results = json.loads((Path(run_dir) / run_folder.FINAL_EVAL).read_text())["results"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return results if isinstance(results, dict) else None


def load_suite(suite_dir: Path) -> dict:
    """The manifest with, per run, its eval arrays (None before any), its final evaluation and, for
    teachers, its decisions per subtask and frame bin."""
    suite_dir = Path(suite_dir)
    suite = json.loads((suite_dir / run_folder.SUITE).read_text())
    for r in suite["runs"]:
        r["eval"] = read_eval(suite_dir / r["id"])
        teacher = any(is_teacher(c) for c in suite["conditions"] if c["name"] == r["condition"])
        r["decision_counts"] = decision_counts(suite_dir / r["id"], suite["budget"]) if teacher else None
        r["final_eval"] = read_final(suite_dir / r["id"])
    suite["dir"] = str(suite_dir)
    suite["plan"], suite["plan_header"] = suite_plan(suite_dir, suite)
    return suite


def suite_plan(suite_dir: Path, suite: dict) -> tuple[analysis_plan.Plan, str]:
    """The suite's analysis plan and a paragraph on how it stands; without one, the default plan, labelled exploratory."""
    plan = analysis_plan.read_plan(suite_dir)
    if plan is None:
        seeds = sorted({r["seed"] for r in suite["runs"]})
        episodes = next((r["options"]["eval_episodes"] for r in suite["runs"] if (r.get("options") or {}).get("eval_episodes")), 1)
        plan = analysis_plan.default_plan(suite["suite"], [c["name"] for c in suite["conditions"]], seeds,
                                          episodes_per_point=episodes, final_episodes=0, status="retrospective")
        return plan, (f"**Exploratory**: this folder has no {analysis_plan.PLAN_NAME}; the project's default plan "
                      "is applied after the data.")
    seen = f"; {len(plan.seen_before)} runs had finished when it was written" if plan.seen_before else ""
    header = (f"Plan: [{analysis_plan.PLAN_NAME}]({analysis_plan.PLAN_NAME}), {plan.status}, written {plan.written}{seen}; "
              f"seeds {', '.join(map(str, plan.seeds))}; margin ±{plan.margin:g}.")
    changed = analysis_plan.changed_after(suite_dir)
    if changed:
        return plan, header + (f" **Exploratory**: the plan changed after {len(changed)} runs had finished under it "
                               f"({', '.join(changed[:5])}{', ...' if len(changed) > 5 else ''}); these are not the "
                               "planned verdicts.")
    return plan, header + f" Every run finished under it as it is now ({analysis_plan.LEDGER_NAME})."


def plan_values(suite: dict) -> dict[str, dict[str, dict[int, float]]]:
    """{metric: {condition: {seed: value}}} for the metrics a plan may name, from the finished runs."""
    sampled, greedy = condition_metrics(suite, "sampled"), condition_metrics(suite, "greedy")

    def by_seed(metrics: dict, key: str) -> dict[str, dict[int, float]]:
        return {c: {int(s): float(v) for s, v in zip(m.get("seed", []), m.get(key, []))} for c, m in metrics.items()}

    return {"auc": by_seed(sampled, "auc"), "checkpoint": by_seed(sampled, "checkpoint"),
            "auc_greedy": by_seed(greedy, "auc"), "auc_late": by_seed(sampled, "auc_late")}


def final_success(run: dict, subtask: str, policy: str) -> float:
    """A run's final-checkpoint success on `subtask` with `policy` (sampled or greedy), NaN if not evaluated."""
    try:
        return float(run["final_eval"][subtask]["sample" if policy == "sampled" else policy]["success_rate"])
    except (KeyError, TypeError, ValueError):
        return math.nan


def run_metrics(frames, success, budget: int) -> dict[str, float]:
    """Final success (at the budget), AUC over [0, budget] and over its last 40%, and frames to each threshold.

    A threshold never reached counts as the budget (a lower bound), flagged by `reached_*`.
    NaN where the run has not been evaluated up to its budget.
    """
    frames, success = np.asarray(frames, float), np.asarray(success, float)
    complete = len(frames) > 0 and frames[0] <= 0 and frames[-1] >= budget
    out = {"final": float(stats.on_grid(frames, success, [budget])[0]) if complete else math.nan,
           "auc": stats.auc(frames, success, 0, budget) if complete else math.nan,
           "auc_late": stats.auc(frames, success, analysis_plan.LATE_FROM * budget, budget) if complete else math.nan}
    for th in THRESHOLDS:
        f = stats.frames_to_threshold(frames, success, th)
        key = f"to{int(th * 100)}"
        out[f"reached_{key}"] = float(f <= budget)
        out[key] = min(f, budget) if complete or f <= budget else math.nan
    return out


def finished_runs(suite: dict) -> list[dict]:
    """The runs evaluated up to their budget (a run still training is in the curves, not the tables)."""
    return [r for r in suite["runs"] if r["eval"] is not None and r["eval"]["frames"][-1] >= suite["budget"]]


def condition_metrics(suite: dict, policy: str = "sampled") -> dict[str, dict[str, np.ndarray]]:
    """Per condition, per metric, the per-seed values of the finished runs; "seed" holds each value's seed."""
    col = f"eval/{suite['target']}/success_{policy}"
    out: dict[str, dict[str, list]] = {c["name"]: {} for c in suite["conditions"]}
    for r in finished_runs(suite):
        if col not in r["eval"] or r["condition"] not in out:
            continue
        values = {**run_metrics(r["eval"]["frames"], r["eval"][col], suite["budget"]),
                  "checkpoint": final_success(r, suite["target"], policy), "seed": r["seed"]}
        for k, v in values.items():
            out[r["condition"]].setdefault(k, []).append(v)
    return {c: {k: np.array(v) for k, v in m.items()} for c, m in out.items()}


def _fmt(x: float, frames: bool) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x / 1e6:.2f}M" if frames and abs(x) >= 1e5 else (f"{x:,.0f}" if frames else f"{x:.3f}")


def _frames_axis(ax, budget: int) -> None:
    """x from 0 to the budget, ticks as 250K / 1.5M (full numbers overlap in narrow panels)."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    ax.set_xlim(0, budget)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: _short_frames(x)))


def _short_frames(x: float) -> str:
    """250K, 1.5M: frame counts short enough for ticks and table cells."""
    return "0" if x == 0 else f"{x / 1e6:g}M" if x >= 1e6 else f"{x / 1e3:g}K"


def _est(e: stats.Estimate, frames: bool) -> str:
    return "n/a" if e.n == 0 else f"{_fmt(e.mean, frames)} [{_fmt(e.lo, frames)}, {_fmt(e.hi, frames)}]"


def results_markdown(suite: dict, policy: str = "sampled") -> str:
    """The suite's results table (markdown) on the target task's success with `policy`."""
    planned = {r["condition"] for r in suite["runs"]}  # a suite run with --only plans some conditions
    metrics = {c: m for c, m in condition_metrics(suite, policy).items() if c in planned}
    labels = {c["name"]: c["label"] for c in suite["conditions"]}
    base = suite["baseline"]
    episodes = next((res["episodes"] for r in suite["runs"] if r.get("final_eval")
                     for res in r["final_eval"].get(suite["target"], {}).values()), None)
    keys = [("final", "final success", False), ("auc", "AUC (mean success)", False)] + [
        (f"to{int(t * 100)}", f"frames to {int(t * 100)}%", True) for t in THRESHOLDS] + [
        ("checkpoint", f"final checkpoint ({episodes or 'n/a'} episodes)", False)]
    lines = [f"# {suite['suite']}: held-out {suite['target']} success ({policy} policy)", "",
             f"Budget {suite['budget']:,} frames per run (scale {suite['scale']}), evaluated every {suite['eval_every']:,} "
             f"frames; {len(finished_runs(suite))} of {len(suite['runs'])} runs finished (the others are left out). "
             "Mean over seeds [95% t interval].", "",
             "| condition | seeds | " + " | ".join(k[1] for k in keys) + " |",
             "|---|---|" + "---|" * len(keys)]
    for name, m in metrics.items():
        n = len(m.get("final", []))
        cells = []
        for key, _, frames in keys:
            cell = _est(stats.mean_ci(m.get(key, [])), frames)
            if key.startswith("to") and n:
                cell += f" ({int(np.nansum(m['reached_' + key]))}/{n} reached)"
            cells.append(cell)
        lines.append(f"| {labels[name]} | {n} | " + " | ".join(cells) + " |")
    welch = {(name, key): stats.diff_test(m.get(key, []), metrics[base].get(key, []))
             for name, m in metrics.items() if name != base for key, _, _ in keys}
    lines += _differences(f"## Differences from {labels[base]}", welch, metrics, labels, keys)
    lines += ["Difference of means over seeds [95% Welch interval], the two-sided p-value of Welch's t-test, "
              "and the same after Holm's correction over the "
              f"{sum(math.isfinite(t.p) for t in welch.values())} tests of this table; significant: Holm p < 0.05, with at "
              f"least {stats.MIN_SEEDS} seeds per condition. "
              "(A bootstrap test is not used: with 3 seeds it rejects a true null about 1 time in 5.) "
              "Frames to a threshold: first crossing, linearly interpolated "
              "between evaluations; a seed that never reaches it counts as the budget (a lower bound).", ""]

    def by_seed(m, key):
        return dict(zip(m.get("seed", []), m.get(key, [])))

    paired = {(name, key): stats.paired_test(by_seed(m, key), by_seed(metrics[base], key))
              for name, m in metrics.items() if name != base for key, _, _ in keys}
    signs = {k: stats.sign_test(by_seed(metrics[k[0]], k[1]), by_seed(metrics[base], k[1])) for k in paired}
    lines += _differences(f"## Paired by seed, against {labels[base]}", paired, metrics, labels, keys, signs)
    lines += ["Runs of one seed start from the same weights and are evaluated on the same held-out seeds, so the "
              "difference is taken seed by seed: mean difference [95% paired t interval], the paired t-test's "
              "two-sided p, Holm's correction over this table, and an exact sign test's p as a check that assumes "
              "nothing about the differences' distribution (with n seeds it cannot go below 2 / 2^n).", ""]
    findings = findings_markdown(suite["plan"], plan_values(suite), labels, suite["plan_header"])
    return "\n".join(lines + findings + _subtask_table(suite, policy, labels, planned)
                     + _choices_table(suite, labels, planned))


def _subtask_table(suite: dict, policy: str, labels: dict, planned: set) -> list[str]:
    """Final-checkpoint success on every subtask per condition: what each curriculum learnt on the way."""
    subtasks = [s for s in SUBTASK_ORDER if any(r.get("final_eval") and s in r["final_eval"] for r in suite["runs"])]
    if not subtasks:
        return []
    lines = [f"## Final checkpoint on every subtask ({policy} policy)", "",
             "Held-out success of each run's final checkpoint (`final_eval.json`), mean over seeds [95% t interval].", "",
             "| condition | seeds | " + " | ".join(subtasks) + " |", "|---|---|" + "---|" * len(subtasks)]
    for c in suite["conditions"]:
        runs = [r for r in finished_runs(suite) if r["condition"] == c["name"] and r.get("final_eval")]
        if c["name"] not in planned or not runs:
            continue
        cells = [_est(stats.mean_ci([final_success(r, s, policy) for r in runs]), False) for s in subtasks]
        lines.append(f"| {labels[c['name']]} | {len(runs)} | " + " | ".join(cells) + " |")
    return lines + [""]


def _condition_counts(suite: dict, name: str) -> np.ndarray:
    """decision_counts of every run of condition `name`, added up."""
    return sum((r["decision_counts"] for r in suite["runs"] if r["condition"] == name),
               np.zeros((len(SUBTASK_ORDER), SHARE_BINS), np.int64))


def _choices_table(suite: dict, labels: dict, planned: set, periods: int = 4) -> list[str]:
    """Each teacher's share of decisions per subtask, over `periods` equal parts of its lead and after the handover."""
    teachers = [c for c in suite["conditions"] if is_teacher(c) and c["name"] in planned]
    if not teachers:
        return []
    edges = np.linspace(0, suite["budget"], SHARE_BINS + 1)
    lines = ["## The teachers' choices", "",
             "Share of each teacher's decisions per subtask (all its runs' decisions together), in equal parts of the "
             "frames before it hands over to the target, then after.", "",
             "| teacher | frames | decisions | " + " | ".join(SUBTASK_ORDER) + " |", "|---|---|---|" + "---|" * len(SUBTASK_ORDER)]
    for c in teachers:
        counts = _condition_counts(suite, c["name"])
        handover = _handover(suite, c["name"]) or suite["budget"]
        cuts = [int(round(handover * k / periods / suite["budget"] * SHARE_BINS)) for k in range(periods + 1)]
        spans = list(zip(cuts, cuts[1:])) + ([(cuts[-1], SHARE_BINS)] if cuts[-1] < SHARE_BINS else [])
        for lo, hi in spans:
            n = counts[:, lo:hi].sum(axis=1)
            shares = n / n.sum() if n.sum() else np.full(len(n), math.nan)
            lines.append(f"| {labels[c['name']]} | {_short_frames(edges[lo])}-{_short_frames(edges[hi])} | {int(n.sum()):,} | "
                         + " | ".join("-" if not math.isfinite(x) else f"{x:.0%}" for x in shares) + " |")
    return lines + [""]


def _differences(title: str, tests: dict, metrics: dict, labels: dict, keys: list, signs: dict | None = None) -> list[str]:
    """A markdown table of (condition, metric) -> DiffTest with Holm's correction over it."""
    adjusted = dict(zip(tests, stats.holm([t.p for t in tests.values()])))
    lines = ["", title, "", "| condition | " + " | ".join(k[1] for k in keys) + " |", "|---|" + "---|" * len(keys)]
    for name in metrics:
        if not any(n == name for n, _ in tests):
            continue
        cells = []
        for key, _, frames in keys:
            t, p_holm = tests[name, key], adjusted[name, key]
            if not math.isfinite(t.p):
                cells.append("n/a (needs 2 seeds each)")
                continue
            sign = "+" if t.diff >= 0 else ""
            sign_p = f", sign p{stats.p_text(signs[name, key])}" if signs is not None and math.isfinite(signs[name, key]) else ""
            cells.append(f"{sign}{_fmt(t.diff, frames)} [{_fmt(t.lo, frames)}, {_fmt(t.hi, frames)}], "
                         f"p{stats.p_text(t.p)}, Holm p{stats.p_text(p_holm)}{sign_p}{' **significant**' if t.significant(p=p_holm) else ''}")
        lines.append(f"| {labels[name]} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _colors(suite: dict) -> dict[str, tuple]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {c["name"]: ("0.35" if c["name"] == suite["baseline"] else cmap(i % 10)) for i, c in enumerate(suite["conditions"])}


def _subtask_color(subtask: str, target: str):
    import matplotlib

    if subtask == target:
        return "black"
    return matplotlib.colormaps["Set1"](SUBTASK_ORDER.index(subtask) % 9 if subtask in SUBTASK_ORDER else 8)


def _grid(suite: dict) -> np.ndarray:
    return np.arange(0, suite["budget"] + suite["eval_every"], suite["eval_every"], dtype=float).clip(max=suite["budget"])


def _curves(suite: dict, name: str, col: str) -> np.ndarray:
    grid = _grid(suite)
    rows = [stats.on_grid(r["eval"]["frames"], r["eval"][col], grid) for r in suite["runs"]
            if r["condition"] == name and r["eval"] is not None and col in r["eval"]]
    return np.array(rows) if rows else np.full((0, len(grid)), math.nan)


def _handover(suite: dict, name: str) -> float | None:
    h = [r["handover"] for r in suite["runs"] if r["condition"] == name and r.get("handover") is not None]
    return float(np.median(h)) if h else None


def plot_curves(suite: dict, path: Path) -> Path:
    import matplotlib
    import matplotlib.pyplot as plt

    colors, target, grid = _colors(suite), suite["target"], _grid(suite)
    manual = [c for c in suite["conditions"] if _first_segments(suite, c["name"])]
    fig = plt.figure(figsize=(12, 8 + 0.25 * len(manual)))
    gs = fig.add_gridspec(3, 2, height_ratios=[3, 3, 0.3 + 0.25 * len(manual)], hspace=0.35)
    for j, policy in enumerate(("sampled", "greedy")):
        for i, metric in enumerate(("success", "return")):
            ax = fig.add_subplot(gs[i, j])
            col = f"eval/{target}/{metric}_{policy}"
            for c in suite["conditions"]:
                curves = _curves(suite, c["name"], col)
                if not len(curves):
                    continue
                mean, lo, hi = stats.band(curves)
                lo, hi = np.clip(lo, 0, 1), np.clip(hi, 0, 1)  # success and return lie in [0, 1]
                ax.plot(grid, mean, color=colors[c["name"]], label=f"{c['label']} (n={len(curves)})")
                ax.fill_between(grid, lo, hi, color=colors[c["name"]], alpha=0.15, linewidth=0)
                h = _handover(suite, c["name"])
                if h is not None:
                    ax.axvline(h, color=colors[c["name"]], linestyle="--", linewidth=1)
            ax.set_title(f"{target} {metric}, {policy} policy (held-out seeds)")
            _frames_axis(ax, suite["budget"])
            ax.set_ylabel(f"{metric} rate" if metric == "success" else "mean return")
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=8, loc="upper left")
    if manual:
        ax = fig.add_subplot(gs[2, :])
        for k, c in enumerate(manual):
            merged: list[list] = []  # a trajectory ending in the target runs on into the target segment
            for start, end, s in _first_segments(suite, c["name"]):
                if merged and merged[-1][2] == s and merged[-1][1] == start:
                    merged[-1][1] = end
                else:
                    merged.append([start, end, s])
            for start, end, s in merged:
                color = _subtask_color(s, target)
                ax.barh(k, end - start, left=start, color=color, edgecolor="white", height=0.8)
                if end - start > suite["budget"] / 30:
                    light = s != target and sum(matplotlib.colors.to_rgb(color)) > 2.0
                    ax.text((start + end) / 2, k, s, ha="center", va="center", fontsize=7,
                            color="black" if light else "white")
        ax.set_yticks(range(len(manual)), [c["label"] for c in manual], fontsize=8)
        _frames_axis(ax, suite["budget"])
        ax.invert_yaxis()
        ax.set_xlabel("learner frames (schedule of the first seed; target in black)")
    fig.suptitle(f"suite {suite['suite']}: mean and 95% interval over seeds (clipped to [0, 1]); dashed: target training begins")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _first_segments(suite: dict, name: str) -> list | None:
    for r in suite["runs"]:
        if r["condition"] == name and r.get("segments") and not (len(r["segments"]) == 1 and r["handover"] is None):
            return r["segments"]
    return None


def plot_segments(suite: dict, path: Path, policy: str = "sampled") -> Path | None:
    """Fig. 5 style: per manual condition, its mean success coloured by the subtask trained."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    target, grid = suite["target"], _grid(suite)
    col = f"eval/{target}/success_{policy}"
    manual = [c for c in suite["conditions"] if _first_segments(suite, c["name"])]
    if not manual:
        return None
    base = stats.band(_curves(suite, suite["baseline"], col))[0] if len(_curves(suite, suite["baseline"], col)) else None
    fig, axes = plt.subplots(1, len(manual), figsize=(4 * len(manual), 3.5), sharey=True, squeeze=False)
    for ax, c in zip(axes[0], manual):
        curves = _curves(suite, c["name"], col)
        if base is not None:
            ax.plot(grid, base, color="0.6", linestyle=":", label="baseline")
        if len(curves):
            mean = stats.band(curves)[0]
            seg_of = lambda f: next((s for a, b, s in _first_segments(suite, c["name"]) if a <= f < b), target)
            pts = np.column_stack([grid, mean])
            lc = LineCollection(np.stack([pts[:-1], pts[1:]], axis=1), colors=[_subtask_color(seg_of(f), target) for f in grid[:-1]],
                                linewidths=2)
            ax.add_collection(lc)
        _frames_axis(ax, suite["budget"])
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(c["label"], fontsize=9)
        ax.set_xlabel("learner frames")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"{target} success ({policy})")
    handles = [plt.Line2D([], [], color=_subtask_color(s, target), linewidth=2, label=s) for s in SUBTASK_ORDER]
    fig.legend(handles=handles, loc="lower center", ncol=9, fontsize=8, bbox_to_anchor=(0.5, -0.14))
    fig.suptitle(f"suite {suite['suite']}: colour = subtask being trained (target {target} in black)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def teacher_shares(suite: dict, name: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(the frames the teacher leads, its decisions per subtask and bin up to them, their share per bin)."""
    h = _handover(suite, name)
    end = suite["budget"] if h is None else h
    counts = _condition_counts(suite, name)[:, :max(1, round(SHARE_BINS * end / suite["budget"]))]
    return end, counts, counts / np.maximum(counts.sum(axis=0, keepdims=True), 1)


def plot_teacher(suite: dict, path: Path) -> Path | None:
    """Per teacher condition, the share of decisions choosing each subtask per frame bin, pooled
    over seeds, up to the handover: after it every decision is the target, and drawn on one
    colour scale with it the teacher's choices (shares of 0.05-0.3) would all look alike."""
    import matplotlib.pyplot as plt

    teachers = [c for c in suite["conditions"] if is_teacher(c)]
    if not teachers:
        return None
    panels = [(c, *teacher_shares(suite, c["name"])) for c in teachers]
    vmax = max(max(float(share.max()) for *_, share in panels), 1e-9)  # one scale: the panels compare
    fig, axes = plt.subplots(len(teachers), 1, figsize=(10, 2.6 * len(teachers)), squeeze=False)
    for ax, (c, end, counts, share) in zip(axes[:, 0], panels):
        im = ax.imshow(share, aspect="auto", origin="lower", cmap="viridis", vmin=0, vmax=vmax,
                       extent=(0, end, -0.5, len(SUBTASK_ORDER) - 0.5), interpolation="nearest")
        ax.set_yticks(range(len(SUBTASK_ORDER)), SUBTASK_ORDER, fontsize=7)
        _frames_axis(ax, end)
        until = f" before {_short_frames(end)}; after it, the target only" if end < suite["budget"] else ""
        ax.set_title(f"{c['label']}: share of decisions per subtask ({int(counts.sum()):,} decisions{until})", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.03, label="share")
    axes[-1, 0].set_xlabel("learner frames")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_suite(suite_dir: Path, policy: str = "sampled") -> list[Path]:
    """Every figure and the table of one suite folder; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    suite_dir = Path(suite_dir)
    suite = load_suite(suite_dir)
    name = suite["suite"]
    written = [plot_curves(suite, suite_dir / f"{name}_curves.png"),
               plot_segments(suite, suite_dir / f"{name}_segments.png", policy),
               plot_teacher(suite, suite_dir / f"{name}_teacher.png")]
    table = suite_dir / f"{name}_results.md"
    table.write_text(results_markdown(suite, policy))
    return [p for p in written if p is not None] + [table]


def plan_commit(suite_dir: Path) -> str | None:
    """The short hash of the commit that added the suite's analysis plan (None outside git or before a commit)."""
    import subprocess

    try:
        out = subprocess.run(["git", "log", "--diff-filter=A", "--format=%h", "--", analysis_plan.PLAN_NAME],
                             cwd=suite_dir, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    commits = out.stdout.split() if out.returncode == 0 else []
    return commits[-1] if commits else None


def findings_summary(folder: Path) -> str:
    """One table of every suite's planned verdicts below `folder` (the README's findings table)."""
    lines = ["| suite | test | the paper says | effect on the primary metric [95% CI], Holm p | verdict | plan |",
             "|---|---|---|---|---|---|"]
    from lab.suites import SUITES

    for suite in sorted((load_suite(d) for d in suite_dirs(folder)), key=lambda x: SUITES.index(x["suite"])):
        suite_dir = Path(suite["dir"])
        plan = suite["plan"]
        labels = {c["name"]: c["label"] for c in suite["conditions"]}
        exploratory = "Exploratory" in suite["plan_header"]
        commit = plan_commit(suite_dir) or "not committed"
        where = f"[{plan.status}, {commit}]({os.path.relpath(suite_dir / analysis_plan.PLAN_NAME, folder)})"
        for r in judge(plan, plan_values(suite)[plan.primary]):
            effects = "; ".join(
                f"vs {side_name(c['than'], labels)}: {c['diff'].diff:+.3f} [{c['diff'].lo:+.3f}, {c['diff'].hi:+.3f}], "
                f"p{stats.p_text(c['diff_holm'])}" if math.isfinite(c["diff"].p) else f"vs {side_name(c['than'], labels)}: n/a"
                for c in r["comparisons"])
            verdict = f"**{r['verdict']}**" + (" (exploratory)" if exploratory else "")
            lines.append(f"| {suite['suite']} | {r['test'].name} | {r['test'].claim} | {effects} | {verdict} | {where} |")
    return "\n".join(lines) + "\n"


def suite_dirs(folder: Path) -> list[Path]:
    """`folder` itself if it is a suite folder, else every suite folder below it (results/scale0.1/pacing...)."""
    folder = Path(folder)
    if (folder / run_folder.SUITE).exists():
        return [folder]
    return sorted(p.parent for p in folder.rglob(run_folder.SUITE))
