"""`tscl bench learn` and `tscl sweep`: real training processes, snapshots evaluated on held-out seeds."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

from lab.sweep import figures, results, runner
from lab.sweep.config import load_sweep, measure_sha
from lab.sweep.results import curves, curves_markdown, done_runs
from lab.bench.time_to_skill import BenchLearnConfig, median_missed_last, measure, parse_task

HAS_TORCH_AC = importlib.util.find_spec("torch_ac") is not None


def test_tasks_are_parsed_and_checked():
    assert parse_task("M1S1:0.8,0.5") == ("M1S1", (0.5, 0.8))
    for bad, message in (("M1S1", "SUBTASK:THRESHOLD"), ("M1S1:0", "thresholds in"), ("M1S1:x", "SUBTASK:THRESHOLD")):
        with pytest.raises(ValueError, match=message):
            parse_task(bad)
    with pytest.raises(ValueError, match="unknown subtask 'Q'"):  # the subtask, against the config's [env] grid
        BenchLearnConfig(tasks=("Q:0.5",))
    with pytest.raises(ValueError, match="eval_every must be >= 1000"):
        BenchLearnConfig(eval_every=10)


def test_a_seed_that_never_reaches_counts_as_the_slowest():
    assert median_missed_last([3, 1, 2]) == 2
    assert median_missed_last([1, None, 2]) == 2
    assert median_missed_last([1, 2, None, None]) is None  # the middle pair holds a miss
    assert median_missed_last([1, 3, 5, None]) == 4


@pytest.mark.integration
@pytest.mark.timeout(240)
@pytest.mark.parametrize("system, update", [("up", 160), ("up-ppo", 4096)]  # frames per update: 2 workers x 16 envs x T
                         + ([("torch-ac", 80), ("torch-ac-ppo", 2048)] if HAS_TORCH_AC else []))  # 16 procs x T
def test_a_run_stops_once_every_threshold_is_passed(system, update):
    # 50 episodes of an untrained policy on M1S1 hold at least one success (about 15% each;
    # none in 50 has odds of 3 in 10,000), so 2% is passed at the first snapshot, long before
    # the budget.
    cfg = BenchLearnConfig(eval_every=2000, episodes=50, max_frames=400_000)
    run = measure(cfg, system, "M1S1:0.02", seed=0)
    frames, seconds = run.reached["0.02"]
    assert frames == run.evals[0][0] and 2000 <= frames < 2000 + update  # the first snapshot past 2000
    assert 0 < seconds <= run.seconds
    assert run.frames < cfg.max_frames, "the run went on to its budget instead of stopping"
    assert run.cpu_s > 0 and run.fps > 0
    assert run.algo == ("ppo" if system.endswith("ppo") else "a2c")


def test_tscl_ups_config_keeps_the_files_algorithm_unless_the_system_names_one(tmp_path):
    from common.runtime.config import load_toml
    from lab.bench.time_to_skill import _up_config

    config = tmp_path / "setting.toml"
    config.write_text('[learner]\nalgo = "ppo"\n\n[ppo]\nepochs = 2\n')  # a PPO sweep's setting, measured as "up"
    cfg = BenchLearnConfig(eval_every=2000, config=str(config))
    written = load_toml(_up_config(cfg, tmp_path, None))
    assert written["learner"] == {"algo": "ppo", "snapshot_every": 2000} and written["ppo"] == {"epochs": 2}
    config.write_text("")
    assert load_toml(_up_config(cfg, tmp_path, "ppo"))["learner"]["algo"] == "ppo"  # up-ppo
    assert "algo" not in load_toml(_up_config(cfg, tmp_path, None))["learner"]  # up: tscl up's default, a2c


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_a_threshold_not_reached_by_the_budget():
    # An untrained policy wins all of 20 episodes with odds far below 1e-10.
    cfg = BenchLearnConfig(eval_every=2000, episodes=20, max_frames=4000)
    run = measure(cfg, "up", "M1S1:1.0", seed=0)
    assert run.reached == {"1": None}
    assert [f // 2000 for f, _, _ in run.evals] == [1, 2]  # a snapshot each time the frames pass a multiple
    assert run.evals[0][1] < run.evals[1][1] and run.frames >= 4000


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_the_snapshots_are_evaluated_on_the_configs_environments(tmp_path):
    # A BabyAI level ([env] grid_file): the snapshot evaluator makes its episodes from the config's
    # [env] table as the training does (before, it made the household's, and failed on the level).
    grid = Path(__file__).resolve().parents[1] / "common" / "env" / "grids" / "babyai.toml"
    config = tmp_path / "babyai.toml"
    config.write_text(f"[env]\ngrid_file = '{grid}'\n[model]\nn_actions = 7\n[up]\nworkers = 1\nenvs_per_worker = 4\n")
    cfg = BenchLearnConfig(tasks=("BabyAI-GoToRedBallGrey-v0:1.0",), eval_every=2000, episodes=10, max_frames=4000,
                           config=str(config), systems=("up",))
    run = measure(cfg, "up", "BabyAI-GoToRedBallGrey-v0:1.0", seed=0)
    assert [f // 2000 for f, _, _ in run.evals] == [1, 2] and run.reached == {"1": None}


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_sweep_resumes_and_measures_a_changed_setting_again(tmp_path):
    path = tmp_path / "s.toml"
    text = ("[sweep]\ntasks = ['M1S1:1.0']\nseeds = 1\neval_every = 2000\nepisodes = 4\nmax_frames = 2000\n"
            "[base.up]\nworkers = 1\nenvs_per_worker = 4\n[settings.small]\n[settings.adam.a2c]\noptimizer = 'adam'\n")
    path.write_text(text)
    out = tmp_path / "out"
    lines = []
    assert runner.run(path, out, log=lines.append) == 0
    assert lines[0] == "run 1 of 2: small M1S1:1.0 seed 0"  # no run of the task yet to say how long
    assert re.fullmatch(r"run 2 of 2: adam M1S1:1.0 seed 0, about \d+ min", lines[2]), lines
    records = done_runs(out)
    assert [r["setting"] for r in records] == ["small", "adam"]
    assert records[1]["changes"] == {"a2c": {"optimizer": "adam"}}
    assert [r["algo"] for r in records] == ["a2c", "a2c"]
    assert all(len(r["load_1min"]) == 2 and min(r["load_1min"]) >= 0 for r in records)  # at each run's start and end
    assert all(r["probe"]["update_ms"] > 0 and r["probe"]["env_step_us"] > 0 for r in records)
    assert (out / "table.md").read_text().count("| M1S1 |") == 2 and (out / "sweep.png").stat().st_size > 0
    curves = (out / "curves.md").read_text()
    assert "| small | 1 |" in curves and "| adam | 1 |" in curves and (out / "curves.png").stat().st_size > 0
    assert "optimizer = \"adam\"" in (out / "configs" / "adam.toml").read_text()
    assert runner.run(path, out) == 0  # nothing left to do
    assert len(done_runs(out)) == 2
    path.write_text(text.replace("'adam'", "'rmsprop'"))
    runner.run(path, out, only=("adam",))
    again = done_runs(out)
    assert len(again) == 3 and again[-1]["setting"] == "adam" and again[-1]["sha"] != records[1]["sha"]
    assert json.loads((out / "runs.jsonl").read_text().splitlines()[-1])["changes"] == {"a2c": {"optimizer": "rmsprop"}}


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_a_killed_sweep_leaves_no_training_behind(procs, tmp_path):
    # Its tscl up and snapshot evaluator get the kernel's parent-death signal: left running, they
    # would take the CPU of the resumed sweep's runs.
    import signal

    from tests.conftest import alive, children_of, wait_for

    path = tmp_path / "s.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:1.0']\nseeds = 1\neval_every = 2000\nepisodes = 4\nmax_frames = 100000000\n"
                    "[base.up]\nworkers = 1\nenvs_per_worker = 4\n[settings.a]\n")
    out = tmp_path / "out"
    p = procs.start("sweep", str(path), "--out", str(out), name="sweep")
    wait_for(lambda: any(out.glob("tmp/*/snapshots/evals.jsonl")), 150, what="a run training and evaluated")
    children = children_of(p.pid)
    assert len(children) == 2, children  # tscl up and the snapshot evaluator
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    wait_for(lambda: not any(alive(c) for c in children), 60, what="the killed sweep's tscl up and evaluator to stop")


def test_a_sweep_leaves_a_run_that_would_not_fit_its_time_box(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:1.0']\nseeds = 1\n[settings.small]\n[settings.adam.a2c]\noptimizer = 'adam'\n")
    bench, settings, _, _ = load_sweep(path)
    out = tmp_path / "out"
    out.mkdir()
    done = json.dumps({"setting": "small", "sha": settings[0].sha, "measure": measure_sha(bench, "M1S1:1.0"),
                       "subtask": "M1S1", "seed": 0, "seconds": 600.0, "frames": bench.max_frames})
    (out / "runs.jsonl").write_text(done + "\n" + '{"setting": "ad')  # and a line torn by a kill
    lines = []
    assert runner.run(path, out, within=0.1, log=lines.append) == 1  # 6 minutes, and a run may take 11
    assert lines == ["not starting adam M1S1:1.0 seed 0: a run may take 11 min, past the time box; "
                     "1 run left, run the same command again to go on"]
    assert (out / "runs.jsonl").read_text() == done + "\n"  # the torn line cut off, nothing run
    with pytest.raises(ValueError, match="--within must be > 0"):
        runner.run(path, out, within=0)


def test_a_sweep_estimates_a_run_by_its_own_setting_first():
    # The memory option runs at a third of the frames/s: its first seed's run says what its second
    # takes, and it must not make every other setting's run look as long. A run that passed every
    # threshold stopped early: the next seed may go to the budget, so a run's pace counts.
    runs = [{"setting": "base", "sha": "b", "measure": "m", "seconds": 250.0, "frames": 500_000},  # stopped at half
            {"setting": "memory", "sha": "mem", "measure": "m", "seconds": 1500.0, "frames": 1_000_000},
            {"setting": "base", "sha": "b", "measure": "other", "seconds": 9000.0, "frames": 1_000_000}]
    assert results.expected_seconds(runs, "m", "b", 1_000_000) == 500.0 + results.RUN_OVERHEAD_S
    assert results.expected_seconds(runs, "m", "mem", 1_000_000) == 1500.0 + results.RUN_OVERHEAD_S
    assert results.expected_seconds(runs, "m", "new", 1_000_000) == 1500.0 + results.RUN_OVERHEAD_S  # not run yet: the slowest
    assert results.expected_seconds(runs, "none", "b", 1_000_000) is None


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.toml")),
                         ids=lambda p: p.name)
def test_every_sweep_file_holds_valid_settings(path):
    # load_sweep builds every setting into the services' configs, as tscl up will.
    _, settings, _, _ = load_sweep(path)
    assert settings


@pytest.mark.parametrize("text, message", [
    ("[sweep]\nseeds = 2.5\n[settings.a]\n", "sweep.seeds must be an integer; got 2.5"),
    ("[sweep]\ntasks = 'M1S1:0.5'\n[settings.a]\n", "sweep.tasks must be a list"),
    ("[sweep]\nmax_frames = 8e5\n[settings.a]\n", "sweep.max_frames must be an integer"),
    ("sweep = 3\n[settings.a]\n", "sweep must be a table"),
    ("[base]\nlr = 1e-3\n[settings.a]\n", "base.lr must be a table, e.g. [base.a2c] lr = 1e-3"),
    ("[settings]\na = 3\n", "settings.a must be a table"),
    ("[settings.a.a2cc]\nlr = 1e-3\n", "settings.a: 'a2cc' is not a known table; the tables are up, learner,"),
    ("[base.a2c]\nlrr = 1e-3\n[settings.a]\n", "settings.a: learner.a2c.lrr is not a known setting"),
    ("[settings.a.up]\nworkers = 0\n", "settings.a: up.workers must be in [1, 256], got 0"),
    ("[settings.a]\nextends = 'b'\n[settings.b.a2c]\nlr = 1e-3\n", "settings.a.extends must name a setting above it (none yet); got 'b'"),
    ("[settings.b.a2c]\nlr = 1e-3\n[settings.a]\nextends = 3\n", "settings.a.extends must name a setting above it (b); got 3"),
])
def test_a_bad_sweep_file_is_one_error_naming_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as caught:
        load_sweep(path)
    assert message in str(caught.value)


def test_a_setting_that_extends_another_is_that_one_with_its_own_changes_merged_over(tmp_path):
    written_out = ("[base.a2c]\nlr = 1e-3\n[settings.mem.model]\nuse_memory = true\nmemory_size = 128\n"
                   "[settings.mem.env]\nroom_bonus = 0.1\n"
                   "[settings.mem-wide.model]\nuse_memory = true\nmemory_size = 256\n[settings.mem-wide.env]\nroom_bonus = 0.1\n"
                   "[settings.mem-wide.a2c]\nentropy_coef = 0.001\n")
    extended = ("[base.a2c]\nlr = 1e-3\n[settings.mem.model]\nuse_memory = true\nmemory_size = 128\n"
                "[settings.mem.env]\nroom_bonus = 0.1\n"
                "[settings.mem-wide]\nextends = 'mem'\n[settings.mem-wide.model]\nmemory_size = 256\n"
                "[settings.mem-wide.a2c]\nentropy_coef = 0.001\n")
    loaded = []
    for i, text in enumerate((written_out, extended)):
        path = tmp_path / f"s{i}.toml"
        path.write_text(text)
        _, settings, changes, _ = load_sweep(path)
        loaded.append(({s.name: (s.sha, s.tables) for s in settings}, changes))
    assert loaded[0] == loaded[1]  # the same settings, known by the same hashes, with the same changes shown
    [(settings, changes)] = loaded[:1]
    assert settings["mem-wide"][1] == {"a2c": {"lr": 1e-3, "entropy_coef": 0.001},
                                       "model": {"use_memory": True, "memory_size": 256}, "env": {"room_bonus": 0.1}}
    assert changes["mem"] == {"model": {"use_memory": True, "memory_size": 128}, "env": {"room_bonus": 0.1}}  # left alone


PROBE = {"update_ms": 12.5, "env_step_us": 20.0}


def fake_measure(monkeypatch, results: dict):
    """Stand-ins in the sweep for bench learn's measure, the frames each setting 'reaches' its
    thresholds at (by its config's lr), or RuntimeError, with the calls in `results['calls']`; and
    for the machine probe, PROBE."""
    from common.runtime.config import load_toml
    from lab.bench.time_to_skill import Run

    def measure(cfg, system, task, seed, log=None, work_dir=None):
        subtask, thresholds = parse_task(task)
        lr = load_toml(cfg.config).get("a2c", {}).get("lr", 1e-3)
        results.setdefault("calls", []).append((lr, task, seed, cfg.max_frames))
        if lr in results.get("fail", ()):
            raise RuntimeError(f"bench learn up {task} seed {seed}: training exited with 1, evaluation with 0:\nTraceback ...")
        frames = int(lr * 1e8)
        return Run(system, subtask, seed, thresholds, reached={f"{t:g}": (frames, 1.0) for t in thresholds},
                   evals=[(frames, 1.0, 1.0)], frames=frames, seconds=1.0, cpu_s=1.0)

    monkeypatch.setattr(runner, "measure", measure)
    monkeypatch.setattr(runner, "probe", lambda: PROBE)


SWEEP = "[sweep]\ntasks = ['M1S1:0.5']\nseeds = 2\nmax_frames = 1000\n[settings.a.a2c]\nlr = 1e-3\n[settings.b.a2c]\nlr = 2e-3\n"


def test_a_sweep_run_again_under_other_options_measures_again_and_tables_only_the_new(tmp_path, monkeypatch):
    results = {}
    fake_measure(monkeypatch, results)
    path, out = tmp_path / "s.toml", tmp_path / "out"
    path.write_text(SWEEP)
    assert runner.run(path, out, seeds=(1, 1, 0)) == 0  # a seed given twice runs once
    assert [(c[0], c[2]) for c in results["calls"]] == [(1e-3, 1), (2e-3, 1), (1e-3, 0), (2e-3, 0)]
    assert "| a | a2c.lr = 0.001 | M1S1 | 50% | 2/2 | 100,000 |" in (out / "table.md").read_text()
    # Another budget, another threshold, another lr for b: every run is measured again ...
    path.write_text(SWEEP.replace("max_frames = 1000", "max_frames = 2000").replace("'M1S1:0.5'", "'M1S1:0.5,0.9'")
                    .replace("lr = 2e-3", "lr = 3e-3"))
    results["calls"] = []
    assert runner.run(path, out, seeds=(0,)) == 0
    assert results["calls"] == [(1e-3, "M1S1:0.5,0.9", 0, 2000), (3e-3, "M1S1:0.5,0.9", 0, 2000)]
    # ... and the table holds only the runs the file makes now: seed 0 alone, b's new lr.
    table = (out / "table.md").read_text()
    assert "| b | a2c.lr = 0.003 | M1S1 | 50% | 1/1 | 300,000 |" in table and "0.002" not in table
    assert "| a | a2c.lr = 0.001 | M1S1 | 90% | 1/1 |" in table and "Each run up to 2,000 frames" in table
    assert len(done_runs(out)) == 6  # the older runs stay in runs.jsonl
    assert all(r["probe"] == PROBE for r in done_runs(out))  # the machine's speed before each run


def test_a_sweep_with_a_rank_table_writes_its_ranking_and_report_writes_it_again(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from cli import app

    fake_measure(monkeypatch, {})
    path, out = tmp_path / "s.toml", tmp_path / "out"
    result = CliRunner().invoke(app, ["sweep", str(path), "--out", str(out), "--report"])
    assert result.exit_code == 2 and "s.toml" in result.output  # no such file
    path.write_text(SWEEP + "[rank]\nkeys = ['M1S1:0.5 frames']\ndefault_against = 'b'\n")
    result = CliRunner().invoke(app, ["sweep", str(path), "--out", str(out), "--report"])
    assert result.exit_code == 2 and "no runs.jsonl in" in result.output and "run the sweep first" in result.output
    assert runner.run(path, out) == 0
    ranked = (out / "ranking.md").read_text()
    assert "| 1 | a | 100,000 |" in ranked and "| 2 | b | 200,000 |" in ranked  # a reaches 50% at lr x 1e8 frames
    assert "Best (a) against b on M1S1 50% (frames), per seed: seed 0: 100,000 against 200,000" in ranked
    for name in ("ranking.md", "table.md"):
        (out / name).unlink()
    result = CliRunner().invoke(app, ["sweep", str(path), "--out", str(out), "--report"])
    assert result.exit_code == 0 and (out / "ranking.md").read_text() == ranked and (out / "table.md").exists()
    assert "Sooner on every seed: **yes**" in result.output


def test_sweep_curves_put_each_evaluation_on_its_point_and_mark_stopped_runs():
    # Snapshots are of the first update past each point (at 16 steps x 32 envs, 512 frames a round):
    # they share a column with the defaults'. Seed 1 passed every threshold at 200K and stopped.
    bench = BenchLearnConfig(tasks=("M1S1:0.5",), eval_every=100_000, episodes=200)
    runs = [{"setting": "a", "subtask": "M1S1", "seed": 1, "evals": [[100_160, 9.0, 0.3], [200_000, 18.0, 0.6]]},
            {"setting": "a", "subtask": "M1S1", "seed": 0, "evals": [[100_512, 9.0, 0.1], [200_192, 18.0, 0.2],
                                                                       [300_032, 27.0, 0.4]]}]
    lines = curves(runs, ["a"], bench.eval_every)
    assert lines == [{"setting": "a", "subtask": "M1S1", "seeds": [0, 1],
                      "points": [{100_000: 0.1, 200_000: 0.2, 300_000: 0.4}, {100_000: 0.3, 200_000: 0.6}]}]
    text = curves_markdown(lines, bench)
    assert "| setting | seeds | 100K | 200K | 300K | last 5 (mean) |" in text
    assert "| a | 2 | 20.0% | 40.0% | 40.0% / stopped | - |" in text  # fewer than five points, and a stopped run
    long = [{"setting": "a", "subtask": "M1S1", "seeds": [0, 1], "points": [{k * 100_000: k / 100 for k in range(1, 26)},
                                                                        {k * 100_000: 0.5 for k in range(1, 26)}]}]
    text = curves_markdown(long, bench)
    header = next(line for line in text.splitlines() if line.startswith("| setting"))
    assert header == "| setting | seeds | 100K | 400K | 700K | 1M | 1.3M | 1.6M | 1.9M | 2.2M | 2.5M | last 5 (mean) |"  # ends at the last
    assert text.splitlines()[-3].endswith("| 36.5% |")  # seed 0's 21..25% and seed 1's 50%: (0.23 + 0.5) / 2
    assert figures.curves_figure(lines, 300_000)[:4] == b"\x89PNG"


def test_a_failed_run_is_kept_and_the_sweep_goes_on(tmp_path, monkeypatch):
    results = {"fail": (1e-3,)}
    fake_measure(monkeypatch, results)
    path, out = tmp_path / "s.toml", tmp_path / "out"
    path.write_text(SWEEP)
    lines = []
    assert runner.run(path, out, seeds=(0,), log=lines.append) == 1  # one failed
    assert [r["setting"] for r in done_runs(out)] == ["b"]
    assert lines[1].startswith("a M1S1:0.5 seed 0 failed, not recorded (run again next time): bench learn up")
    assert "Traceback" in (out / "failed" / "a-M1S1-s0.log").read_text()
    results["fail"] = ()
    assert runner.run(path, out, seeds=(0,)) == 0 and [r["setting"] for r in done_runs(out)] == ["b", "a"]
    assert not (out / "failed" / "a-M1S1-s0.log").exists()


def test_one_sweep_command_at_a_time_per_folder(tmp_path, monkeypatch):
    from common.runtime.folder_lock import FolderInUse, hold_folder

    fake_measure(monkeypatch, {})
    path, out = tmp_path / "s.toml", tmp_path / "out"
    path.write_text(SWEEP)
    (out / runner.WORK_NAME / "tscl-bench-learn-left").mkdir(parents=True)  # a killed sweep's
    with hold_folder(out, "sweep folder", "--out"):
        with pytest.raises(FolderInUse, match="sweep folder .* is in use by another process .*give another --out"):
            runner.run(path, out)
    assert (out / runner.WORK_NAME).exists() and not done_runs(out)
    assert runner.run(path, out) == 0 and not (out / runner.WORK_NAME).exists()
