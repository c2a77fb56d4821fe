"""The `tscl` command: one typer sub-app per command group, thin wrappers over `services/` and `common/`.

Nothing happens at import time beyond building the typer apps; heavy imports (torch, zenoh,
minigrid) happen inside the commands so that `tscl --help` is fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

app = typer.Typer(
    help="Curriculum RL for a household instruction-following agent, distributed over zenoh.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts name TOML tables like [sweep]: print them, do not parse them as markup
)
env_app = typer.Typer(help="Inspect the household environment.", no_args_is_help=True, rich_markup_mode=None)
bench_app = typer.Typer(help="Benchmarks that print figures.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(env_app, name="env")
app.add_typer(bench_app, name="bench")


# ---------------------------------------------------------------------------------------
# env: demo, render  (owned by the environment work)
# ---------------------------------------------------------------------------------------

EnvSubtaskOpt = Annotated[str, typer.Option("--subtask", help="Subtask id of the grid, M1S1..M3S3.")]
EnvSeedOpt = Annotated[int, typer.Option("--seed", min=0, help="Reset seed of the episode.")]
GridOpt = Annotated[Optional[Path], typer.Option("--grid", help="Subtask grid TOML file (default: the built-in grid).")]


def _household(subtask: str, grid_file: Optional[Path], **kwargs):
    """The env for `subtask`; a bad id or grid file raises ValueError naming what is allowed."""
    from common.env.household import HouseholdEnv
    from common.env.subtasks import grid_or_default

    return HouseholdEnv(subtask=subtask, grid=grid_or_default(grid_file), **kwargs)


@env_app.command("demo")
def env_demo(
    subtask: EnvSubtaskOpt = "M3S3",
    seed: EnvSeedOpt = 0,
    steps: Annotated[int, typer.Option(help="Random steps to play after the reset.")] = 5,
    grid: GridOpt = None,
) -> None:
    """Print the mission, an ASCII map of one episode and a few random steps."""
    import numpy as np

    with _CliError():
        if steps < 0:
            raise ValueError(f"--steps must be >= 0, got {steps}")
        env = _household(subtask, grid)
    from common.env.household import ASCII_LEGEND, Actions

    _, info = env.reset(seed=seed)
    typer.echo(f"subtask {info['subtask']}  seed {seed}  max_steps {info['max_steps']}")
    typer.echo(f"mission ({info['mission_kind']}, {info['template']}): {env.mission}")
    target = info["target"]
    typer.echo(f"target: {target['color'] or ''} {target['type']} in the {target['room']} at {target['pos']}".replace("  ", " "))
    for r in info["rooms"]:
        typer.echo(f"room {r['type']}: top-left {r['top_left']}, {r['width']}x{r['height']} (walls included)")
    typer.echo(env.ascii_map())
    typer.echo(ASCII_LEGEND)
    rng = np.random.default_rng(seed)
    for t in range(1, steps + 1):
        action = Actions(int(rng.integers(len(Actions))))
        _, reward, terminated, truncated, step_info = env.step(action)
        typer.echo(f"step {t}: {action.name:<12} reward {reward:.3f}" + (f"  -> {step_info['outcome']}" if step_info else ""))
        if terminated or truncated:
            break
    if steps:
        typer.echo(env.ascii_map())


@env_app.command("render")
def env_render(
    out: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
    subtask: EnvSubtaskOpt = "M3S3",
    seed: EnvSeedOpt = 0,
    tile_size: Annotated[int, typer.Option(help="Pixels per grid cell.")] = 32,
    grid: GridOpt = None,
) -> None:
    """Save a picture of the whole map of one episode (the agent's view highlighted)."""
    with _CliError():
        if not 8 <= tile_size <= 128:
            raise ValueError(f"--tile-size must be in [8, 128], got {tile_size}")
        if not out.parent.is_dir():
            raise FileNotFoundError(f"--out: no such directory {out.parent}")
        env = _household(subtask, grid, render_mode="rgb_array")
    import numpy as np
    import pygame

    env.tile_size = tile_size
    env.reset(seed=seed)
    image = env.render()
    pygame.image.save(pygame.surfarray.make_surface(np.transpose(image, (1, 0, 2))), str(out))
    typer.echo(f"wrote {out} ({image.shape[1]}x{image.shape[0]} px): {env.mission}")


# ---------------------------------------------------------------------------------------
# bench: env, train
# ---------------------------------------------------------------------------------------


@bench_app.command("env")
def bench_env(
    steps: Annotated[int, typer.Option(help="Steps per run and env.")] = 20_000,
    runs: Annotated[int, typer.Option(help="Runs per env; the median is reported.")] = 5,
    seed: Annotated[int, typer.Option(min=0, help="Seed of resets and random actions.")] = 0,
) -> None:
    """Steps/s (random actions, resets included) per spatial level vs MiniGrid-MultiRoom-N4-S5-v1."""
    with _CliError():
        if steps < 100 or runs < 1:
            raise ValueError(f"--steps must be >= 100 and --runs >= 1, got {steps} and {runs}")
    from lab import bench_env as bench
    from lab import report

    report.show(bench.tables(bench.bench_env(steps=steps, runs=runs, seed=seed), steps=steps, runs=runs))


@bench_app.command("teacher")
def bench_teacher(
    curriculum: Annotated[Optional[list[str]], typer.Option("--curriculum", help="Curriculum to measure (repeatable; default online and sampling).")] = None,
    episodes: Annotated[int, typer.Option(help="Episodes per throughput repeat.")] = 2000,
    delay_episodes: Annotated[int, typer.Option(help="Episodes per delay repeat, sent one at a time.")] = 500,
    repeats: Annotated[int, typer.Option(help="Repeats of each measurement.")] = 5,
    window: Annotated[int, typer.Option(help="Throughput: most episodes awaiting their decision at once.")] = 64,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON line per curriculum instead of a table.")] = False,
) -> None:
    """Teacher decisions/s and episode-to-decision delay over zenoh (a router here, the teacher as a process)."""
    from lab import bench_teacher as bench
    from lab import report

    with _CliError():
        cfg = bench.BenchTeacherConfig(curricula=tuple(curriculum or ("online", "sampling")), episodes=episodes,
                                       delay_episodes=delay_episodes, repeats=repeats, window=window)
    results = bench.run(cfg)
    if json_out:
        typer.echo(report.json_lines(results))
    else:
        report.show(bench.tables(results, cfg))


@bench_app.command("learner")
def bench_learner(
    subtask: Annotated[str, typer.Option(help="Subtask the recorded rollouts come from.")] = "M1S1",
    frames: Annotated[int, typer.Option(help="Frames the learner trains on per repeat.")] = 100_000,
    repeats: Annotated[int, typer.Option(help="Repeats per mode; medians are shown.")] = 3,
    envs: Annotated[int, typer.Option(help="Environments per recorded rollout (a round's batch: workers x envs).")] = 16,
    frames_per_env: Annotated[int, typer.Option(help="Steps per environment in a recorded rollout.")] = 5,
    mode: Annotated[Optional[list[str]], typer.Option("--mode", help="sync, pipelined or async (repeatable; default all).")] = None,
) -> None:
    """The learner's maximum consumption rate, fed pre-recorded trajectories over zenoh (no workers)."""
    from lab import bench_learner as bench
    from lab import report

    with _CliError():
        cfg = bench.BenchLearnerConfig(subtask=subtask, frames=frames, repeats=repeats, envs=envs,
                                       frames_per_env=frames_per_env, **({"modes": tuple(mode)} if mode else {}))
    load = report.Load()
    results = bench.run(cfg)
    report.show(bench.tables(results, cfg, load.text()))


@bench_app.command("worker")
def bench_worker(
    subtask: Annotated[str, typer.Option(help="Subtask the worker collects on.")] = "M1S1",
    envs: Annotated[int, typer.Option(help="Environments in the worker and in the in-process peer.")] = 16,
    frames_per_env: Annotated[int, typer.Option(help="Steps per environment in a rollout.")] = 5,
    frames: Annotated[int, typer.Option(help="Frames per repeat.")] = 50_000,
    repeats: Annotated[int, typer.Option(help="Repeats of the worker and the peer, alternating; medians are shown.")] = 3,
    tcp: Annotated[bool, typer.Option("--tcp", help="Also measure the worker with zenoh's shared memory off, every payload through TCP (a worker on another host).")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the figures as one JSON line instead of tables.")] = False,
) -> None:
    """A worker's CPU per frame and its split (collection, messages, zenoh), vs the same collection in one process."""
    from lab import bench_worker as bench
    from lab import report

    with _CliError():
        cfg = bench.BenchWorkerConfig(subtask=subtask, envs=envs, frames_per_env=frames_per_env, frames=frames,
                                      repeats=repeats, tcp=tcp)
    load = report.Load()
    results = bench.run(cfg)
    if json_out:
        typer.echo(report.json_lines([{"load": load.text(), **results}]))
    else:
        report.show(*bench.tables(results, cfg, load.text()))


@bench_app.command("train")
def bench_train(
    subtask: Annotated[str, typer.Option(help="Subtask every system trains on.")] = "M1S1",
    frames: Annotated[int, typer.Option(help="Frames each system trains on per repeat.")] = 100_000,
    repeats: Annotated[int, typer.Option(help="Repeats of each system, interleaved; medians are shown.")] = 3,
    system: Annotated[Optional[list[str]], typer.Option("--system", help="up-<sync|pipelined|async>-<workers>[x<envs per worker>], local or torch-ac (repeatable; default all).")] = None,
    envs: Annotated[int, typer.Option(help="Environments per worker and in the local reference.")] = 16,
    torch_ac_procs: Annotated[int, typer.Option(help="torch-ac's env processes.")] = 16,
    threads: Annotated[int, typer.Option(help="torch threads of every training and acting process.")] = 1,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON line per system instead of a table.")] = False,
) -> None:
    """Training frames/s and peak RSS: tscl up (sync/async, 1 and 2 workers), the local reference and torch-ac."""
    from lab import bench_train as bench
    from lab import report

    with _CliError():
        cfg = bench.BenchTrainConfig(subtask=subtask, frames=frames, repeats=repeats, envs=envs, threads=threads,
                                     torch_ac_procs=torch_ac_procs, systems=tuple(system or bench.default_systems()))
    load = report.Load()
    results = bench.run(cfg, on_result=lambda s, r, fps: typer.echo(f"{s} repeat {r + 1}: {fps:,.0f} frames/s", err=True))
    if json_out:
        typer.echo(report.json_lines(bench.json_rows(results)))
    else:
        report.show(*bench.tables(results, cfg, load.text()))


@bench_app.command("learn")
def bench_learn(
    task: Annotated[Optional[list[str]], typer.Option("--task", help="SUBTASK:THRESHOLDS, success on held-out seeds (repeatable; default M1S1:0.5,0.8 and M2S1:0.5).")] = None,
    system: Annotated[Optional[list[str]], typer.Option("--system", help="up or torch-ac (repeatable; default both).")] = None,
    seeds: Annotated[int, typer.Option(help="Seeds per system and task; medians are shown.")] = 2,
    eval_every: Annotated[int, typer.Option(help="Frames between evaluated snapshots.")] = 50_000,
    episodes: Annotated[int, typer.Option(help="Held-out episodes per evaluation (sampled policy).")] = 200,
    max_frames: Annotated[int, typer.Option(help="Frames after which a run stops, threshold or not.")] = 2_000_000,
    config: ConfigOpt = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Also append every run as a JSON line to this file.")] = None,
) -> None:
    """Frames and seconds until held-out success passes each threshold: tscl up against torch-ac's A2C."""
    from lab import bench_learn as bench
    from lab import report
    from services import settings

    with _CliError():
        settings.check_config(config)
        cfg = bench.BenchLearnConfig(tasks=tuple(task or bench.BenchLearnConfig.tasks),
                                     systems=tuple(system or bench.BenchLearnConfig.systems), seeds=seeds,
                                     eval_every=eval_every, episodes=episodes, max_frames=max_frames, config=_str(config))
        if out is not None:  # opened now: a path it cannot append to fails before the first run, not after it
            open(out, "a").close()
    load = report.Load()

    def log(r) -> None:
        typer.echo(f"{r.system} {r.subtask} seed {r.seed}: {bench.reached_text(r.reached)}; {r.fps:,.0f} frames/s, "
                   f"{r.cpu_per_kframe:.2f} CPU-s per 1K frames", err=True)
        if out is not None:
            with open(out, "a") as f:
                f.write(report.json_lines([bench.record(r)]) + "\n")

    rows = bench.summarise([bench.record(r) for r in bench.run(cfg, log)])
    report.show(bench.tables(rows, cfg, load.text()))


# ---------------------------------------------------------------------------------------
# services: up, router, learner, worker, teacher, monitor, evaluate
# ---------------------------------------------------------------------------------------

# Options shared by several commands, defined once. None means "not given": the TOML file or
# the dataclass default applies.
RunOpt = Annotated[Optional[str], typer.Option("--run", help="Run name; keys live under tscl/<run>/.")]
ConnectOpt = Annotated[Optional[list[str]], typer.Option("--connect", help="zenoh endpoint to connect to (repeatable), e.g. tcp/10.0.0.5:7447.")]
ZenohConfigOpt = Annotated[Optional[Path], typer.Option("--zenoh-config", help="zenoh JSON5 config file (TLS, auth, access control).")]
ConfigOpt = Annotated[Optional[Path], typer.Option("--config", help="TOML file with tables up, learner, worker, teacher, curriculum, eval, model, a2c, zenoh (any others are refused).")]
RunDirOpt = Annotated[Optional[Path], typer.Option("--run-dir", help="Run folder for checkpoints, logs and metrics.")]
DeviceOpt = Annotated[Optional[str], typer.Option("--device", help="torch device of the learner (and evaluator): cpu, cuda, cuda:1, ...")]
ModeOpt = Annotated[Optional[str], typer.Option("--mode", help="sync (true A2C rounds), pipelined (rounds one version behind, V-trace) or async (V-trace).")]
SeedOpt = Annotated[Optional[int], typer.Option("--seed", help="Seed of weights, reset seeds and teacher.")]
ResumeOpt = Annotated[Optional[bool], typer.Option("--resume/--no-resume", help="Continue from the run folder's saved state.")]
SubtaskOpt = Annotated[Optional[str], typer.Option("--subtask", help="Subtask id M1S1..M3S3 (workers run it until a teacher assigns one).")]


CurriculumOpt = Annotated[Optional[str], typer.Option("--curriculum", help="target, manual, online, window, sampling, naive or uniform.")]
TrajectoryOpt = Annotated[Optional[str], typer.Option("--trajectory", help="manual: subtask trajectory A, B or C.")]
PacingOpt = Annotated[Optional[int], typer.Option("--pacing", help="manual: learner frames per subtask.")]
OrderingOpt = Annotated[Optional[str], typer.Option("--ordering", help="manual: regular, anti or random.")]
TeacherFramesOpt = Annotated[Optional[int], typer.Option("--teacher-frames", help="Frames the teacher leads before the target task.")]


class _CliError:
    """Turns config and input errors into one line on stderr and exit status 2, without a traceback."""

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if exc is not None and isinstance(exc, (ValueError, OSError)):  # OSError: no such file, a folder for a file, ...
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2)
        return False


def _str(x: Optional[Path]) -> Optional[str]:
    return None if x is None else str(x)


def _configs(config: Optional[Path], **cli: dict):
    """The configs of the services among `cli`'s tables, from the file with the options given on top."""
    from services import settings

    return settings.configs(config, tuple(t for t in cli if t in settings.SERVICES), **cli)


def _zenoh_client(connect, zenoh_config) -> dict:
    return {"mode": None, "connect": tuple(connect) if connect else None, "config_file": _str(zenoh_config)}


@app.command()
def up(
    run: RunOpt = None,
    listen: Annotated[Optional[str], typer.Option("--listen", help="Endpoint of the embedded router.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes.")] = None,
    envs_per_worker: Annotated[Optional[int], typer.Option("--envs-per-worker", help="Environments per worker.")] = None,
    frames: Annotated[Optional[int], typer.Option("--frames", help="Frame budget; the run stops by itself there.")] = None,
    mode: ModeOpt = None,
    subtask: SubtaskOpt = None,
    run_dir: RunDirOpt = None,
    seed: SeedOpt = None,
    resume: ResumeOpt = None,
    progress: Annotated[Optional[bool], typer.Option("--progress/--no-progress", help="Live progress display.")] = None,
    curriculum: CurriculumOpt = None,
    trajectory: TrajectoryOpt = None,
    pacing: PacingOpt = None,
    ordering: OrderingOpt = None,
    teacher_frames: TeacherFramesOpt = None,
    eval_every: Annotated[Optional[int], typer.Option("--eval-every", help="Evaluate the target task on held-out seeds every N learner frames (0: never).")] = None,
    eval_episodes: Annotated[Optional[int], typer.Option("--eval-episodes", help="Episodes per evaluation and policy.")] = None,
    device: DeviceOpt = None,
    config: ConfigOpt = None,
):
    """Run the whole system on this machine: embedded router, learner, workers, and a teacher with --curriculum."""
    from services import settings
    from services import up as up_service

    with _CliError():
        cur = dict(name=curriculum, trajectory=trajectory, pacing=pacing, ordering=ordering, teacher_frames=teacher_frames)
        with_teacher = curriculum is not None or "curriculum" in settings.tables_in(config)
        cfgs = _configs(
            config, zenoh={}, curriculum=cur, teacher={}, eval=dict(device=device),
            up=dict(run=run, listen=listen, workers=workers, envs_per_worker=envs_per_worker, frames=frames,
                    mode=mode, subtask=subtask, run_dir=_str(run_dir), seed=seed, resume=resume, progress=progress,
                    eval_every=eval_every, eval_episodes=eval_episodes),
            learner=dict(device=device), worker={},
        )
        settings.check_curriculum_options(cur, cfgs["teacher"].curriculum.name if with_teacher else None)
        from common.env.subtasks import DEFAULT_GRID
        from common.runtime.config import load_toml

        up_service.check_tables(load_toml(config))
        DEFAULT_GRID.get(cfgs["up"].subtask)
        if cfgs["up"].resume:
            from common.agent.training import check_resume

            check_resume(cfgs["up"].folder, cfgs["learner"].model)
    from common.runtime.lifecycle import setup_process

    stop = setup_process("up", threads=1, stop_within=60.0)  # its children's stops, then a kill, come first
    with _CliError():
        teacher_cfg = cfgs["teacher"] if with_teacher else None
        raise typer.Exit(up_service.run(cfgs["up"], cfgs["learner"], cfgs["worker"], stop, teacher_cfg, cfgs["eval"]))


@app.command()
def router(
    listen: Annotated[Optional[list[str]], typer.Option("--listen", help="Endpoint to listen on (repeatable); default tcp/0.0.0.0:7447, or the config file's.")] = None,
    zenoh_config: ZenohConfigOpt = None,
):
    """Run a standalone zenoh router that learner, teacher and workers --connect to."""
    from common.wire.transport import ZenohOptions

    with _CliError():
        default = () if zenoh_config else ("tcp/0.0.0.0:7447",)
        opts = ZenohOptions(mode="router", listen=tuple(listen) if listen else default, config_file=_str(zenoh_config))
    from common.runtime.lifecycle import setup_process
    from services import router as router_service

    stop = setup_process("router", threads=1)
    with _CliError():
        router_service.run(opts, stop)


@app.command()
def learner(
    run: RunOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    mode: ModeOpt = None,
    run_dir: RunDirOpt = None,
    frames: Annotated[Optional[int], typer.Option("--frames", help="Stop after this many frames (0: never).")] = None,
    resume: ResumeOpt = None,
    seed: SeedOpt = None,
    device: DeviceOpt = None,
    config: ConfigOpt = None,
):
    """Run the learner alone: trains on trajectories from any worker, broadcasts weights."""
    with _CliError():
        cfg = _configs(config, zenoh=_zenoh_client(connect, zenoh_config),
                       learner=dict(run=run, mode=mode, run_dir=_str(run_dir), max_frames=frames, resume=resume, seed=seed,
                                    device=device))["learner"]
    from services import learner as learner_service

    with _CliError():
        learner_service.main(cfg)


@app.command()
def worker(
    run: RunOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    worker_id: Annotated[Optional[str], typer.Option("--id", help="Worker id (default host-pid).")] = None,
    envs: Annotated[Optional[int], typer.Option("--envs", help="Environments in this process.")] = None,
    subtask: SubtaskOpt = None,
    frames: Annotated[Optional[int], typer.Option("--frames", help="Stop after this many frames (0: never).")] = None,
    seed: SeedOpt = None,
    config: ConfigOpt = None,
):
    """Run one rollout worker: joins a running learner and contributes trajectories."""
    with _CliError():
        cfg = _configs(config, zenoh=_zenoh_client(connect, zenoh_config),
                       worker=dict(run=run, worker_id=worker_id, envs=envs, subtask=subtask, max_frames=frames, seed=seed))["worker"]
    from services import worker as worker_service

    with _CliError():
        worker_service.main(cfg)


@app.command()
def teacher(
    run: RunOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    run_dir: RunDirOpt = None,
    resume: ResumeOpt = None,
    curriculum: CurriculumOpt = None,
    trajectory: TrajectoryOpt = None,
    pacing: PacingOpt = None,
    ordering: OrderingOpt = None,
    teacher_frames: TeacherFramesOpt = None,
    seed: SeedOpt = None,
    config: ConfigOpt = None,
):
    """Run the teacher alone: turns episode returns into subtask assignments and publishes each decision."""
    from services import settings

    with _CliError():
        cur = dict(name=curriculum, trajectory=trajectory, pacing=pacing, ordering=ordering,
                   teacher_frames=teacher_frames, seed=seed)
        cfg = _configs(config, zenoh=_zenoh_client(connect, zenoh_config), curriculum=cur,
                       teacher=dict(run=run, run_dir=_str(run_dir), resume=resume))["teacher"]
        settings.check_curriculum_options(cur, cfg.curriculum.name)
    from services import teacher as teacher_service

    with _CliError():
        teacher_service.main(cfg)


@app.command()
def monitor(
    run: Annotated[str, typer.Option("--run", help="Run name to watch.")] = "default",
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    json_lines: Annotated[bool, typer.Option("--json", help="Print one decision per line as JSON, for piping.")] = False,
):
    """Watch a run live: per-subtask Q, probability, episodes and success, and the latest decisions."""
    from common.wire.topics import check_name
    from common.wire.transport import ZenohOptions

    with _CliError():
        check_name(run, "run")
        opts = ZenohOptions(mode="client", connect=tuple(connect or ()), config_file=_str(zenoh_config))
    from common.runtime.lifecycle import setup_process
    from services import monitor as monitor_service

    stop = setup_process("monitor", threads=1, level=30)
    with _CliError():
        monitor_service.run(run, opts, stop, as_json=json_lines)


@app.command()
def evaluate(
    checkpoint: Annotated[Path, typer.Argument(help="A checkpoint.pt written by the learner.")],
    subtask: Annotated[Optional[list[str]], typer.Option("--subtask", help="Subtask id to evaluate on (repeatable; all: every subtask).")] = None,
    episodes: Annotated[int, typer.Option("--episodes", min=1, max=100_000, help="Episodes per subtask and policy (seeds from the evaluation range).")] = 200,
    policy: Annotated[str, typer.Option("--policy", help="greedy, sample (or sampled) or both.")] = "both",
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    out: Annotated[Optional[Path], typer.Option("--out", help="Also write the JSON report to this file (atomically).")] = None,
    device: Annotated[str, typer.Option("--device", help="torch device for inference: cpu, cuda, ...")] = "cpu",
    config: ConfigOpt = None,
):
    """Success rate, mean return and length of a checkpoint on held-out layouts, per subtask and policy.

    A checkpoint holds its model's options ([model]); --config's [model] is read only for one
    written without them (before tscl kept them).
    """
    import json
    import time

    with _CliError():
        from common.env.subtasks import DEFAULT_GRID

        subtasks = list(DEFAULT_GRID.ids) if subtask == ["all"] else (subtask or [DEFAULT_GRID.target])
        for s in subtasks:
            DEFAULT_GRID.get(s)
        policy = {"sampled": "sample"}.get(policy, policy)  # the spelling of `tscl plot` and the README
        if policy not in ("greedy", "sample", "both"):
            raise ValueError(f"--policy must be greedy, sample or both, got {policy!r}")
        if not checkpoint.is_file():
            raise FileNotFoundError(f"checkpoint {str(checkpoint)!r} does not exist")
        if out is not None and out.is_dir():  # found now, not after every episode has run
            raise ValueError(f"--out {str(out)!r} is a folder; give the path of a JSON file")
        model_cfg = _configs(config, zenoh={}, worker={})["worker"].model
        from common.rl.model import resolve_device

        resolve_device(device, "--device")
    import torch

    from common.agent.policy import Policy
    from common.agent.training import load_model
    from common.rl.evaluation import evaluate as run_eval

    torch.set_num_threads(1)
    with _CliError():
        model, version, frames = load_model(checkpoint, model_cfg)
    cpu = time.process_time()
    results: dict[str, dict] = {}
    for mode in ("greedy", "sample") if policy == "both" else (policy,):
        for s in subtasks:
            pol = Policy(model.cfg, greedy=mode == "greedy", device=device)  # fresh: the same draws on every subtask
            pol.model = model
            results.setdefault(s, {})[mode] = run_eval(pol, s, episodes)
    report = {"checkpoint": str(checkpoint), "version": version, "frames": frames, "results": results,
              "cpu_s": round(time.process_time() - cpu, 2)}
    if out is not None:
        from common.runtime.checkpoint import save_json

        save_json(out, report)
    if json_out:
        typer.echo(json.dumps(report))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{checkpoint} (version {version}, {frames:,} frames; episodes took {report['cpu_s']:.1f} CPU-s)")
    for col in ("subtask", "policy", "episodes", "success rate", "mean return", "mean length"):
        table.add_column(col, justify="right")
    for s, by_mode in results.items():
        for mode, r in by_mode.items():
            table.add_row(s, mode, str(r["episodes"]), f"{r['success_rate']:.1%}", f"{r['mean_return']:.3f}", f"{r['mean_length']:.1f}")
    Console().print(table)


# ---------------------------------------------------------------------------------------
# experiments: experiment, plan, findings, plot
# ---------------------------------------------------------------------------------------


@app.command()
def experiment(
    suite: Annotated[list[str], typer.Argument(metavar="SUITE[=SEEDS]", help="trajectory, pacing, ordering or teacher (paper figs. 4-7), or SUITE=SEEDS; several run one after the other.")],
    out: Annotated[Path, typer.Option("--out", help="Folder of the suites; runs go to OUT/SUITE/CONDITION-sSEED/.")] = Path("experiments"),
    scale: Annotated[float, typer.Option("--scale", help="Multiplies every frame count (budget 5M, pacing, teacher frames).")] = 1.0,
    seeds: Annotated[int, typer.Option("--seeds", help="Seeds per condition (of each SUITE given without =SEEDS).")] = 3,
    first_seed: Annotated[int, typer.Option("--first-seed", min=0, help="First seed (add seeds to a finished suite).")] = 0,
    jobs: Annotated[int, typer.Option("--jobs", help="Runs side by side, each a tscl up with its own router port.")] = 1,
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Run only this condition (repeatable), e.g. baseline, B.")] = None,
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
    from lab import experiment as experiment_service
    from lab import progress as progress_lab
    from lab import suites as suites_lab
    from services import settings

    with _CliError():
        settings.check_config(config)
        cfgs = [experiment_service.ExperimentConfig(
            suite=name, out=str(out), scale=scale, seeds=n, first_seed=first_seed, jobs=jobs, only=tuple(only or ()),
            workers=workers, envs_per_worker=envs_per_worker, mode=mode, eval_episodes=eval_episodes,
            final_episodes=final_episodes, config=_str(config), plot=plot, reuse=reuse)
            for name, n in suites_lab.parse_suites(suite, default_seeds=seeds)]
        # Until this command has measured a rate, the last runs finished in OUT say what one takes.
        pace = experiment_service.Pace(within, prior=progress_lab.finished_run_rates(out) if within else ())
    with _CliError():
        raise typer.Exit(experiment_service.main(cfgs, pace))


@app.command("plan")
def plan_cmd(
    suite: Annotated[str, typer.Argument(help="trajectory, pacing, ordering or teacher.")],
    out: Annotated[Path, typer.Option("--out", help="Folder of the suites; the plan goes to OUT/SUITE/analysis_plan.json.")] = Path("experiments"),
    scale: Annotated[float, typer.Option("--scale", help="The suite's --scale (it names the pacing conditions).")] = 1.0,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Seeds 0 .. SEEDS-1 are analysed.")] = 5,
    eval_episodes: Annotated[int, typer.Option("--eval-episodes", min=1, help="Episodes per evaluation point of the runs still to train.")] = 200,
    final_episodes: Annotated[int, typer.Option("--final-episodes", min=0, help="Episodes per subtask and policy on final checkpoints.")] = 500,
    retrospective: Annotated[bool, typer.Option("--retrospective", help="The plan is written after its data: say so in it.")] = False,
    replace: Annotated[bool, typer.Option("--replace", help="Overwrite a plan under which no run has finished yet.")] = False,
) -> None:
    """Write a suite's analysis plan (metrics, tests, margin, Holm families, seeds) before its runs; tscl experiment then follows it."""
    from lab import analysis_plan
    from lab import experiment as experiment_lab
    from lab import suites as suites_lab

    with _CliError():
        specs = suites_lab.plan(suite, scale=scale, seeds=seeds)
        names = [c.name for c in suites_lab.conditions(suite, scale)]
        suite_dir = out / suite
        seen = tuple(s.id for s in specs if experiment_lab.finished(suite_dir / s.id, s.frames))
        written = analysis_plan.default_plan(suite, names, list(range(seeds)), episodes_per_point=eval_episodes,
                                             final_episodes=final_episodes,
                                             status="retrospective" if retrospective else "prospective", seen_before=seen)
        path = analysis_plan.write_plan(suite_dir, written, replace=replace)
    typer.echo(f"wrote {path} ({written.status}; {len(written.tests)} tests on {written.primary}, margin ±{written.margin}; "
               f"{len(seen)} runs already finished{': ' + ', '.join(seen) if seen else ''})")


@app.command()
def sweep(
    file: Annotated[Path, typer.Argument(help="Sweep file: [sweep] options, [base.TABLE] and [settings.NAME.TABLE] (see lab/sweeps/).")],
    out: Annotated[Path, typer.Option("--out", help="Folder of runs.jsonl, table.md, sweep.png, curves.md, curves.png and the settings' configs.")] = Path("results/sweep"),
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Settings to run (repeatable; default all).")] = None,
    seed: Annotated[Optional[list[int]], typer.Option("--seed", help="Seeds to run (repeatable; default 0 .. [sweep] seeds - 1).")] = None,
    within: Annotated[Optional[float], typer.Option("--within", help="Hours: a run that would end past them (its setting's pace so far says, or the slowest setting's for one not run yet) is left for the next command, exit status 1.")] = None,
) -> None:
    """Settings of tscl up compared by frames and seconds to held-out success (resumable: run it again to go on)."""
    import signal
    import sys

    from lab import sweep as sweep_lab

    with _CliError():
        sweep_lab.load_sweep(file)
    # SIGTERM unwinds like Ctrl-C, so the run in progress stops its processes (it is measured again next time).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with _CliError():
        left = sweep_lab.run(file, out, only=tuple(only or ()), seeds=tuple(seed or ()), within=within,
                             log=lambda text: typer.echo(text, err=True))
    if (out / "table.md").exists():
        typer.echo((out / "table.md").read_text())
    raise typer.Exit(1 if left else 0)


@app.command()
def progress(
    out: Annotated[Path, typer.Argument(help="The --out folder of the suites.")],
    suite: Annotated[list[str], typer.Option("--suite", help="SUITE=SEEDS, repeatable, in the order they run (e.g. trajectory=5).")],
    scale: Annotated[float, typer.Option("--scale", help="The suites' --scale.")] = 1.0,
    hours: Annotated[float, typer.Option("--hours", help="Throughput over the training of the last HOURS.")] = 24.0,
    final_episodes: Annotated[int, typer.Option("--final-episodes", help="The suites' --final-episodes.")] = 500,
    json_out: Annotated[bool, typer.Option("--json", help="One JSON object instead of text.")] = False,
) -> None:
    """How far a campaign of tscl experiment suites is: runs finished, frames to go, throughput and time left."""
    import dataclasses
    import json

    from lab import progress as progress_lab
    from lab import suites as suites_lab

    with _CliError():
        suites = suites_lab.parse_suites(suite)
        if not out.is_dir():
            raise FileNotFoundError(f"no such folder {out}")
        if not hours > 0:
            raise ValueError(f"--hours must be > 0, got {hours}")
        rows = progress_lab.suite_progress(out, suites, scale, final_episodes)
        rate = progress_lab.throughput(out, hours)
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


@app.command()
def findings(
    folder: Annotated[Path, typer.Argument(help="A folder written by tscl experiment (its suites, each with analysis_plan.json).")],
) -> None:
    """Every suite's verdicts as its analysis plan says, one table (also written to FOLDER/findings.md)."""
    from lab import plots

    with _CliError():
        if not folder.is_dir():
            raise FileNotFoundError(f"no such folder {folder}")
        if not plots.suite_dirs(folder):
            raise FileNotFoundError(f"no suite.json in {folder} or its subfolders: run tscl experiment first")
        table = plots.findings_summary(folder)
    (folder / "findings.md").write_text(table)
    typer.echo(table)


@app.command()
def plot(
    folder: Annotated[Path, typer.Argument(help="A folder written by tscl experiment (or one suite folder in it).")],
    policy: Annotated[str, typer.Option("--policy", help="Policy of the segments figure and the table: sampled (or sample) or greedy.")] = "sampled",
):
    """Learning curves like the paper's figs. 4-7 and a results table (markdown) for each suite in FOLDER."""
    from lab import plots

    with _CliError():
        policy = {"sample": "sampled"}.get(policy, policy)  # the spelling of `tscl evaluate`
        if policy not in ("sampled", "greedy"):
            raise ValueError(f"--policy must be sampled or greedy, got {policy!r}")
        if not folder.is_dir():
            raise FileNotFoundError(f"no such folder {folder}")
        found = plots.suite_dirs(folder)
        if not found:
            raise FileNotFoundError(f"no suite.json in {folder} or its subfolders: run tscl experiment first")
    for suite_dir in found:
        for path in plots.plot_suite(suite_dir, policy):
            typer.echo(f"wrote {path}")


if __name__ == "__main__":
    app()
