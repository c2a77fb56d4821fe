"""The `tscl` command: the services' commands here, the others in `lab/` (experiments, benchmarks, env).

Nothing happens at import time beyond building the typer apps; heavy imports (torch, zenoh,
minigrid) happen inside the commands so that `tscl --help` is fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from common.runtime.cli import (
    AlgoOpt,
    CliError,
    ConfigOpt,
    ConnectOpt,
    CurriculumOpt,
    DeviceOpt,
    ModeOpt,
    OrderingOpt,
    PacingOpt,
    ResumeOpt,
    RunDirOpt,
    RunOpt,
    SeedOpt,
    SubtaskOpt,
    TeacherFramesOpt,
    TrajectoryOpt,
    ZenohConfigOpt,
    as_str,
)
from lab.commands.bench import bench_app
from lab.commands.env import env_app
from lab.commands.experiment import lab_app

app = typer.Typer(
    help="Curriculum RL for a household instruction-following agent, distributed over zenoh.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts name TOML tables like [sweep]: print them, do not parse them as markup
)
app.add_typer(env_app, name="env")
app.add_typer(bench_app, name="bench")


def _configs(config: Optional[Path], **cli: dict):
    """The configs of the services among `cli`'s tables, from the file with the options given on top."""
    from services import settings

    return settings.configs(config, tuple(t for t in cli if t in settings.SERVICES), **cli)


def _zenoh_client(connect, zenoh_config) -> dict:
    return {"mode": None, "connect": tuple(connect) if connect else None, "config_file": as_str(zenoh_config)}


@app.command()
def up(
    run: RunOpt = None,
    listen: Annotated[Optional[str], typer.Option("--listen", help="Endpoint of the embedded router.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes.")] = None,
    envs_per_worker: Annotated[Optional[int], typer.Option("--envs-per-worker", help="Environments per worker.")] = None,
    frames: Annotated[Optional[int], typer.Option("--frames", help="Frame budget; the run stops by itself there.")] = None,
    mode: ModeOpt = None,
    algo: AlgoOpt = None,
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

    with CliError():
        cur = dict(name=curriculum, trajectory=trajectory, pacing=pacing, ordering=ordering, teacher_frames=teacher_frames)
        with_teacher = settings.teacher_runs(config, curriculum)
        cfgs = _configs(
            config, zenoh={}, curriculum=cur, teacher={}, eval=dict(device=device),
            up=dict(run=run, listen=listen, workers=workers, envs_per_worker=envs_per_worker, frames=frames,
                    mode=mode, subtask=subtask, run_dir=as_str(run_dir), seed=seed, resume=resume, progress=progress,
                    eval_every=eval_every, eval_episodes=eval_episodes),
            learner=dict(device=device, algo=algo), worker={},
        )
        settings.check_curriculum_options(cur, cfgs["teacher"].curriculum.name if with_teacher else None, config)
        from common.env.factory import check_contract
        from common.runtime.config import load_toml

        up_service.check_tables(load_toml(config))
        env = cfgs["learner"].env
        if cfgs["up"].subtask:
            env.grid.check(cfgs["up"].subtask)
        check_contract(env, cfgs["learner"].model)
        if cfgs["up"].resume:
            from common.agent.training import check_resume, training_settings

            learner = cfgs["learner"]
            check_resume(cfgs["up"].folder, learner.model, learner.algo,
                         training_settings(learner.algo_cfg, cfgs["up"].frames), env)
    from common.runtime.lifecycle import setup_process

    stop = setup_process("up", threads=1, stop_within=60.0)  # its children's stops, then a kill, come first
    with CliError():
        teacher_cfg = cfgs["teacher"] if with_teacher else None
        raise typer.Exit(up_service.run(cfgs["up"], cfgs["learner"], cfgs["worker"], stop, teacher_cfg, cfgs["eval"]))


@app.command()
def router(
    listen: Annotated[Optional[list[str]], typer.Option("--listen", help="Endpoint to listen on (repeatable); default tcp/0.0.0.0:7447, or the config file's.")] = None,
    zenoh_config: ZenohConfigOpt = None,
):
    """Run a standalone zenoh router that learner, teacher and workers --connect to."""
    from common.wire.transport import ZenohOptions

    with CliError():
        default = () if zenoh_config else ("tcp/0.0.0.0:7447",)
        opts = ZenohOptions(mode="router", listen=tuple(listen) if listen else default, config_file=as_str(zenoh_config))
    from common.runtime.lifecycle import setup_process
    from services import router as router_service

    stop = setup_process("router", threads=1)
    with CliError():
        router_service.run(opts, stop)


@app.command()
def learner(
    run: RunOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    mode: ModeOpt = None,
    algo: AlgoOpt = None,
    run_dir: RunDirOpt = None,
    frames: Annotated[Optional[int], typer.Option("--frames", help="Stop after this many frames (0: never).")] = None,
    resume: ResumeOpt = None,
    seed: SeedOpt = None,
    device: DeviceOpt = None,
    config: ConfigOpt = None,
):
    """Run the learner alone: trains on trajectories from any worker, broadcasts weights."""
    with CliError():
        cfg = _configs(config, zenoh=_zenoh_client(connect, zenoh_config),
                       learner=dict(run=run, mode=mode, algo=algo, run_dir=as_str(run_dir), max_frames=frames, resume=resume,
                                    seed=seed, device=device))["learner"]
    from services import learner as learner_service

    with CliError():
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
    with CliError():
        cfg = _configs(config, zenoh=_zenoh_client(connect, zenoh_config),
                       worker=dict(run=run, worker_id=worker_id, envs=envs, subtask=subtask, max_frames=frames, seed=seed))["worker"]
    from services import worker as worker_service

    with CliError():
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

    with CliError():
        cur = dict(name=curriculum, trajectory=trajectory, pacing=pacing, ordering=ordering,
                   teacher_frames=teacher_frames, seed=seed)
        cfg = _configs(config, zenoh=_zenoh_client(connect, zenoh_config), curriculum=cur,
                       teacher=dict(run=run, run_dir=as_str(run_dir), resume=resume))["teacher"]
        settings.check_curriculum_options(cur, cfg.curriculum.name, config)
    from services import teacher as teacher_service

    with CliError():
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

    with CliError():
        check_name(run, "run")
        opts = ZenohOptions(mode="client", connect=tuple(connect or ()), config_file=as_str(zenoh_config))
    from common.runtime.lifecycle import setup_process
    from services import monitor as monitor_service

    stop = setup_process("monitor", threads=1, level=30)
    with CliError():
        monitor_service.run(run, opts, stop, as_json=json_lines)


@app.command()
def evaluate(
    checkpoint: Annotated[Path, typer.Argument(help="A checkpoint.pt written by the learner.")],
    subtask: Annotated[Optional[list[str]], typer.Option("--subtask", help="Subtask id to evaluate on (repeatable; all: every subtask).")] = None,
    episodes: Annotated[int, typer.Option("--episodes", min=1, max=100_000, help="Episodes per subtask and policy (seeds from the evaluation range).")] = 200,
    policy: Annotated[str, typer.Option("--policy", help="greedy, sample (or sampled) or both.")] = "both",
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables (with the outcome counts).")] = False,
    out: Annotated[Optional[Path], typer.Option("--out", help="Also write the JSON report to this file (atomically).")] = None,
    device: Annotated[str, typer.Option("--device", help="torch device for inference: cpu, cuda, ...")] = "cpu",
    config: ConfigOpt = None,
):
    """Success rate, mean return and length of a checkpoint on held-out layouts, per subtask and policy, and
    how the episodes ended (success, wrong object, wrong appliance, timeout) by mission kind, target room,
    room word, room count and the doors on the way (none, open, closed).

    A checkpoint holds its model's options ([model]); --config's [model] is read only for one
    written without them (before tscl kept them).
    """
    import json

    from lab.checkpoint import evaluate as checkpoint_eval

    with CliError():
        if out is not None and out.is_dir():  # found now, not after every episode has run
            raise ValueError(f"--out {str(out)!r} is a folder; give the path of a JSON file")
        request = checkpoint_eval.check(checkpoint, subtask, episodes, policy, device, config)
        loaded = checkpoint_eval.load(checkpoint, request.model, request.env, request.subtasks)
    report = checkpoint_eval.run(request, loaded)
    if out is not None:
        from common.runtime.checkpoint import save_json

        save_json(out, report)
    if json_out:
        typer.echo(json.dumps(report))
    else:
        checkpoint_eval.show(report)


@app.command()
def visualize(
    checkpoint: Annotated[Path, typer.Argument(help="A checkpoint.pt written by the learner.")],
    out: Annotated[Path, typer.Option("--out", help="The animation to write: F.gif, or F.mp4 where ffmpeg is installed.")],
    subtask: Annotated[str, typer.Option("--subtask", help="Subtask id of the [env] grid (M1S1..M3S3 on the household's).")] = "M3S3",
    episodes: Annotated[int, typer.Option("--episodes", min=1, max=1000, help="Episodes, one after the other.")] = 3,
    policy: Annotated[str, typer.Option("--policy", help="greedy, or sample (or sampled).")] = "sample",
    seed: Annotated[int, typer.Option("--seed", help="First episode's seed, as an index in the evaluation range (0: tscl evaluate's first episode).")] = 0,
    fps: Annotated[int, typer.Option("--fps", help="Frames per second.")] = 10,
    tile_size: Annotated[int, typer.Option("--tile-size", help="Pixels per grid cell.")] = 16,
    device: Annotated[str, typer.Option("--device", help="torch device for inference: cpu, cuda, ...")] = "cpu",
    config: ConfigOpt = None,
):
    """Render a checkpoint's held-out episodes to a GIF (or MP4): the map, the mission, each step's action and the outcome."""
    from lab.checkpoint import evaluate as checkpoint_eval
    from lab.checkpoint import visualize as visualize_lab

    with CliError():
        worker_cfg = checkpoint_eval.worker_settings(config)
        film = visualize_lab.check(subtask, worker_cfg.env, episodes, seed, policy, fps, tile_size, out)
        checkpoint_eval.check_checkpoint(checkpoint, device)
        model, version, frames = checkpoint_eval.load(checkpoint, worker_cfg.model, worker_cfg.env, (subtask,))
    shown = visualize_lab.record(film, model, device)
    for e in shown["episodes"]:
        typer.echo(f"seed {e['seed']}: {e['outcome']} after {e['steps']} steps")
    typer.echo(f"wrote {out}: {shown['frames']} frames at {fps} fps ({film.mode} policy, version {version}, {frames:,} frames)")


# The experiment commands come after the services' in `tscl --help`.
app.registered_commands += lab_app.registered_commands

if __name__ == "__main__":
    app()
