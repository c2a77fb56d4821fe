"""The experiment commands of `tscl`: experiment, plan, findings, plot, progress and sweep (the work
is `lab.campaign`'s, `lab.sweep`'s and `lab.analysis`'s)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from common.runtime.cli import CliError, ConfigOpt, ModeOpt, as_str

lab_app = typer.Typer()
"""Its commands are top-level commands of `tscl` (cli.py adds them)."""


ExtraOpt = Annotated[bool, typer.Option("--extra", help="Also the conditions beyond the paper's figure (teacher: windowMC, the window teacher with the settings of the original TSCL code for Minecraft).")]


def _suite_folders(folders: list[Path]) -> list[list[Path]]:
    """Each folder's suite folders; FileNotFoundError for a folder that is missing or holds none."""
    from lab.analysis import suite_data

    found = []
    for folder in folders:
        if not folder.is_dir():
            raise FileNotFoundError(f"no such folder {folder}")
        found.append(suite_data.suite_dirs(folder))
        if not found[-1]:
            raise FileNotFoundError(f"no suite.json in {folder} or its subfolders: run tscl experiment first")
    return found


@lab_app.command()
def experiment(
    suite: Annotated[list[str], typer.Argument(metavar="SUITE[=SEEDS]", help="trajectory, pacing, ordering or teacher (paper figs. 4-7), or SUITE=SEEDS; several run one after the other.")],
    out: Annotated[Path, typer.Option("--out", help="Folder of the suites; runs go to OUT/SUITE/CONDITION-sSEED/.")] = Path("experiments"),
    scale: Annotated[float, typer.Option("--scale", help="Multiplies every frame count (budget 5M, pacing, teacher frames).")] = 1.0,
    seeds: Annotated[int, typer.Option("--seeds", help="Seeds per condition (of each SUITE given without =SEEDS).")] = 3,
    first_seed: Annotated[int, typer.Option("--first-seed", min=0, help="First seed (add seeds to a finished suite).")] = 0,
    jobs: Annotated[int, typer.Option("--jobs", help="Runs side by side, each a tscl up with its own router port.")] = 1,
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Run only this condition (repeatable), e.g. baseline, B.")] = None,
    extra: ExtraOpt = False,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes per run.")] = None,
    envs_per_worker: Annotated[Optional[int], typer.Option("--envs-per-worker", help="Environments per worker.")] = None,
    mode: ModeOpt = None,
    eval_episodes: Annotated[Optional[int], typer.Option("--eval-episodes", help="Episodes per evaluation and policy.")] = None,
    final_episodes: Annotated[int, typer.Option("--final-episodes", help="Episodes per subtask and policy on each run's final checkpoint (0: none).")] = 500,
    plot: Annotated[bool, typer.Option("--plot/--no-plot", help="Plot the suite when every run is done.")] = True,
    reuse: Annotated[bool, typer.Option("--reuse/--no-reuse", help="Copy a finished identical run of another suite in OUT (the baseline, manual B) instead of training it again.")] = True,
    config: ConfigOpt = None,
    within: Annotated[Optional[float], typer.Option("--within", metavar="HOURS", help="Time box: start a run only if it is expected to finish within HOURS of now (at the frames/s measured so far, or else of the last runs finished in OUT), then exit; run again to go on.")] = None,
):
    """Run the paper's comparisons over seeds, one suite after the other (resumable: run it again to continue), and plot each."""
    from lab.campaign import experiment as experiment_service
    from lab.campaign import progress as progress_lab
    from lab.campaign import suites as suites_lab
    from lab.campaign.time_box import Pace
    from services import settings

    with CliError():
        settings.check_config(config)
        cfgs = [experiment_service.ExperimentConfig(
            suite=name, out=str(out), scale=scale, seeds=n, first_seed=first_seed, jobs=jobs, only=tuple(only or ()), extra=extra,
            workers=workers, envs_per_worker=envs_per_worker, mode=mode, eval_episodes=eval_episodes,
            final_episodes=final_episodes, config=as_str(config), plot=plot, reuse=reuse)
            for name, n in suites_lab.parse_suites(suite, default_seeds=seeds)]
        # Until this command has measured a rate, the last runs finished in OUT say what one takes.
        pace = Pace(within, prior=progress_lab.finished_run_rates(out) if within else ())
    with CliError():
        raise typer.Exit(experiment_service.main(cfgs, pace))


@lab_app.command("plan")
def plan_cmd(
    suite: Annotated[str, typer.Argument(help="trajectory, pacing, ordering or teacher.")],
    out: Annotated[Path, typer.Option("--out", help="Folder of the suites; the plan goes to OUT/SUITE/analysis_plan.json.")] = Path("experiments"),
    scale: Annotated[float, typer.Option("--scale", help="The suite's --scale (it names the pacing conditions).")] = 1.0,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Seeds 0 .. SEEDS-1 are analysed.")] = 5,
    eval_episodes: Annotated[int, typer.Option("--eval-episodes", min=1, help="Episodes per evaluation point of the runs still to train.")] = 200,
    final_episodes: Annotated[int, typer.Option("--final-episodes", min=0, help="Episodes per subtask and policy on final checkpoints.")] = 500,
    retrospective: Annotated[bool, typer.Option("--retrospective", help="The plan is written after its data: say so in it.")] = False,
    replace: Annotated[bool, typer.Option("--replace", help="Overwrite a plan under which no run has finished yet.")] = False,
    extra: ExtraOpt = False,
) -> None:
    """Write a suite's analysis plan (metrics, tests, margin, Holm families, seeds) before its runs; tscl experiment then follows it."""
    from lab.campaign import run_state
    from lab.analysis import analysis_plan
    from lab.campaign import suites as suites_lab

    with CliError():
        specs = suites_lab.plan(suite, scale=scale, seeds=seeds, extra=extra)
        names = [c.name for c in suites_lab.conditions(suite, scale, extra)]
        suite_dir = out / suite
        seen = tuple(s.id for s in specs if run_state.finished(suite_dir / s.id, s.frames))
        written = analysis_plan.default_plan(suite, names, list(range(seeds)), episodes_per_point=eval_episodes,
                                             final_episodes=final_episodes,
                                             status="retrospective" if retrospective else "prospective", seen_before=seen)
        path = analysis_plan.write_plan(suite_dir, written, replace=replace)
    typer.echo(f"wrote {path} ({written.status}; {len(written.tests)} tests on {written.primary}, margin ±{written.margin}; "
               f"{len(seen)} runs already finished{': ' + ', '.join(seen) if seen else ''})")


@lab_app.command()
def sweep(
    file: Annotated[Path, typer.Argument(help="Sweep file: [sweep] options, [base.TABLE] and [settings.NAME.TABLE] (see configs/sweeps/).")],
    out: Annotated[Path, typer.Option("--out", help="Folder of runs.jsonl, table.md, sweep.png, curves.md, curves.png, outcomes.md (resumable) and the settings' configs.")] = Path("results/sweep"),
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Settings to run (repeatable; default all).")] = None,
    seed: Annotated[Optional[list[int]], typer.Option("--seed", help="Seeds to run (repeatable; default 0 .. [sweep] seeds - 1).")] = None,
    within: Annotated[Optional[float], typer.Option("--within", help="Hours: a run that would end past them (its setting's pace so far says, or the slowest setting's for one not run yet) is left for the next command, exit status 1; in a resumable sweep the run training then is stopped (it checkpoints) and the next command resumes it.")] = None,
    report: Annotated[bool, typer.Option("--report", help="Run nothing: write the tables, curves and ranking again from OUT/runs.jsonl.")] = False,
) -> None:
    """Settings of tscl up compared by frames and seconds to held-out success (resumable: run it again to go on)."""
    import signal
    import sys

    from lab.sweep import runner
    from lab.sweep.config import load_sweep

    with CliError():
        load_sweep(file)
        if report:
            runner.report(file, out)
    if report:
        for name in ("table.md", "ranking.md"):
            if (out / name).exists():
                typer.echo((out / name).read_text())
        raise typer.Exit(0)
    # SIGTERM unwinds like Ctrl-C, so the run in progress stops its processes (it is measured again next
    # time; a resumable sweep's checkpoints and is resumed).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with CliError():
        left = runner.run(file, out, only=tuple(only or ()), seeds=tuple(seed or ()), within=within,
                          log=lambda text: typer.echo(text, err=True))
    if (out / "table.md").exists():
        typer.echo((out / "table.md").read_text())
    raise typer.Exit(1 if left else 0)


@lab_app.command()
def progress(
    out: Annotated[Path, typer.Argument(help="The --out folder of the suites (or of the sweep).")],
    suite: Annotated[Optional[list[str]], typer.Option("--suite", help="SUITE=SEEDS, repeatable, in the order they run (e.g. trajectory=5).")] = None,
    sweep: Annotated[Optional[Path], typer.Option("--sweep", help="A tscl sweep file instead of suites: its runs finished and part-trained in OUT.")] = None,
    scale: Annotated[float, typer.Option("--scale", help="The suites' --scale.")] = 1.0,
    hours: Annotated[float, typer.Option("--hours", help="Throughput over the training of the last HOURS.")] = 24.0,
    final_episodes: Annotated[int, typer.Option("--final-episodes", help="The suites' --final-episodes.")] = 500,
    json_out: Annotated[bool, typer.Option("--json", help="One JSON object instead of text.")] = False,
    extra: ExtraOpt = False,
) -> None:
    """How far a campaign of tscl experiment suites (or a tscl sweep) is: runs finished, frames to go, throughput and time left."""
    import dataclasses
    import json

    from lab.campaign import progress as progress_lab
    from lab.campaign import suites as suites_lab
    from lab.sweep.resumable import sweep_progress

    with CliError():
        if bool(suite) == (sweep is not None):
            raise ValueError("give --suite SUITE=SEEDS (repeatable) for tscl experiment's suites, or --sweep FILE for a sweep")
        suites = suites_lab.parse_suites(suite) if suite else []
        if not out.is_dir() and sweep is None:  # a sweep not started yet has its plan to report
            raise FileNotFoundError(f"no such folder {out}")
        if not hours > 0:
            raise ValueError(f"--hours must be > 0, got {hours}")
        rows = progress_lab.suite_progress(out, suites, scale, final_episodes, extra)
        swept = sweep_progress(out, sweep) if sweep is not None else None
        rate = progress_lab.throughput(out, hours)
    if swept is not None:
        _echo_sweep(swept, rate, hours, json_out)
        return
    left = sum(r.frames_total - r.frames_done for r in rows)
    eta_h = left / rate["fps"] / 3600 if rate["fps"] else None
    if json_out:
        typer.echo(json.dumps({"suites": [dataclasses.asdict(r) for r in rows], "throughput": rate,
                               "frames_left": left, "hours_left": eta_h}))
        return
    for r in rows:
        shared = f", {r.shared} shared with an earlier suite" if r.shared else ""
        typer.echo(f"{r.suite} ({r.seeds} seed{'s' * (r.seeds != 1)}): {r.finished} of {r.runs} runs finished ({r.final_evaluated} finally "
                   f"evaluated{shared}), {r.running} under way; {r.frames_done / 1e6:.1f}M of {r.frames_total / 1e6:.1f}M "
                   f"frames trained")
    typer.echo(f"all: {sum(r.frames_done for r in rows) / 1e6:.1f}M of {sum(r.frames_total for r in rows) / 1e6:.1f}M "
               f"frames trained, {left / 1e6:.1f}M to go")
    typer.echo(f"throughput: {rate['fps']:,.0f} frames/s over {rate['training_s'] / 3600:.2f} h of training in the last "
               f"{hours:g} h ({rate['frames'] / 1e6:.1f}M frames)" +
               (f"; at that rate {eta_h:.1f} h to go" if eta_h is not None else ""))


def _echo_sweep(swept: dict, rate: dict, hours: float, json_out: bool) -> None:
    import json

    if json_out:
        typer.echo(json.dumps({"sweep": swept, "throughput": rate, "hours_left": swept["hours_left"]}))
        return
    typer.echo(f"sweep: {swept['done']} of {swept['planned']} runs finished, {len(swept['part_trained'])} part-trained")
    for r in swept["part_trained"]:
        typer.echo(f"  {r['run']}: {r['frames']:,} of {r['max_frames']:,} frames, {r['attempts']} attempt"
                   f"{'s' * (r['attempts'] != 1)}, {r['seconds'] / 3600:.2f} h{' (an attempt open: training now, or its sweep was killed)' if r['open'] else ''}"
                   f"{' (no checkpoint: the next command trains it afresh)' if r['afresh'] else ''}; "
                   f"latest evaluation {r['latest']}")
    typer.echo(f"throughput: {rate['fps']:,.0f} frames/s over {rate['training_s'] / 3600:.2f} h of training in the last "
               f"{hours:g} h; at most {swept['frames_left'] / 1e6:.1f}M frames to go"
               + (f", each run at its setting's pace at most {swept['hours_left']:.1f} h" if swept["hours_left"] is not None else ""))


@lab_app.command()
def findings(
    folders: Annotated[list[Path], typer.Argument(metavar="FOLDER...", help="Folders written by tscl experiment (their suites, each with analysis_plan.json); several put their campaigns side by side.")],
    name: Annotated[Optional[list[str]], typer.Option("--name", help="Column name of each FOLDER, in order (default: the folder's name).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write the table to this file too.")] = None,
) -> None:
    """Every suite's verdicts as its analysis plan says, one table (also written to FOLDER/findings.md); with several FOLDERs, one column each."""
    from lab.analysis import tables
    from lab.campaign.suites import SUITES

    with CliError():
        _suite_folders(folders)
        names = list(name or [f.name for f in folders])
        if len(names) != len(folders):
            raise ValueError(f"--name is given {len(names)} times for {len(folders)} folders: once per folder, or never")
        if out is not None and not out.parent.is_dir():
            raise FileNotFoundError(f"--out {out}: no such folder {out.parent}")
        if len(folders) == 1:
            table = tables.findings_summary(folders[0], SUITES)
        else:
            table = tables.findings_side_by_side(folders, names, out.parent if out else Path("."), SUITES)
    if len(folders) == 1:
        (folders[0] / "findings.md").write_text(table)
    if out is not None:
        out.write_text(table)
    typer.echo(table)


@lab_app.command()
def plot(
    folders: Annotated[list[Path], typer.Argument(metavar="FOLDER...", help="A folder written by tscl experiment (or one suite folder in it); several: their campaigns side by side.")],
    policy: Annotated[str, typer.Option("--policy", help="Policy of the segments figure and the table: sampled (or sample) or greedy.")] = "sampled",
    name: Annotated[Optional[list[str]], typer.Option("--name", help="With several folders: the panel name of each, in order (default: the folder's name).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="With several folders: where SUITE_students.png goes, one per suite they all have.")] = None,
):
    """Learning curves like the paper's figs. 4-7 and a results table (markdown) for each suite in FOLDER; with several, each suite's curves a panel per folder."""
    import json

    from lab.analysis import plots, suite_data

    with CliError():
        policy = {"sample": "sampled"}.get(policy, policy)  # the spelling of `tscl evaluate`
        if policy not in ("sampled", "greedy"):
            raise ValueError(f"--policy must be sampled or greedy, got {policy!r}")
        found = _suite_folders(folders)
        names = list(name or [f.name for f in folders])
        if len(folders) > 1 and (out is None or len(names) != len(folders)):
            raise ValueError("with several folders give --out DIR, and --name once per folder or never")
        if len(folders) == 1 and (out is not None or name):
            raise ValueError("--out and --name are for several folders; one folder's figures go into it")
    if len(folders) == 1:
        for suite_dir in found[0]:
            for path in plots.plot_suite(suite_dir, policy):
                typer.echo(f"wrote {path}")
        return
    import matplotlib

    matplotlib.use("Agg")
    by_suite = [{json.loads((d / "suite.json").read_text())["suite"]: d for d in dirs} for dirs in found]
    out.mkdir(parents=True, exist_ok=True)
    for suite in [s for s in by_suite[0] if all(s in b for b in by_suite)]:
        loaded = [suite_data.load_suite(b[suite]) for b in by_suite]
        typer.echo(f"wrote {plots.plot_students(loaded, names, out / f'{suite}_students.png', policy)}")
