"""`tscl bench learn` and `tscl sweep`: real training processes, snapshots evaluated on held-out seeds."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

from lab import sweep
from lab.bench_learn import BenchLearnConfig, _median, measure, parse_task

HAS_TORCH_AC = importlib.util.find_spec("torch_ac") is not None


def test_tasks_are_parsed_and_checked():
    assert parse_task("M1S1:0.8,0.5") == ("M1S1", (0.5, 0.8))
    for bad, message in (("M1S1", "SUBTASK:THRESHOLD"), ("M1S1:0", "thresholds in"), ("M1S1:x", "SUBTASK:THRESHOLD"),
                         ("Q:0.5", "unknown subtask")):
        with pytest.raises(ValueError, match=message):
            parse_task(bad)
    with pytest.raises(ValueError, match="eval_every must be >= 1000"):
        BenchLearnConfig(eval_every=10)


def test_a_seed_that_never_reaches_counts_as_the_slowest():
    assert _median([3, 1, 2]) == 2
    assert _median([1, None, 2]) == 2
    assert _median([1, 2, None, None]) is None  # the middle pair holds a miss
    assert _median([1, 3, 5, None]) == 4


@pytest.mark.integration
@pytest.mark.timeout(240)
@pytest.mark.parametrize("system", ["up"] + (["torch-ac"] if HAS_TORCH_AC else []))
def test_a_run_stops_once_every_threshold_is_passed(system):
    # 50 episodes of an untrained policy on M1S1 hold at least one success (about 15% each;
    # none in 50 has odds of 3 in 10,000), so 2% is passed at the first snapshot, long before
    # the budget.
    cfg = BenchLearnConfig(eval_every=2000, episodes=50, max_frames=400_000)
    run = measure(cfg, system, "M1S1:0.02", seed=0)
    frames, seconds = run.reached["0.02"]
    assert frames == run.evals[0][0] and 2000 <= frames < 4000
    assert 0 < seconds <= run.seconds
    assert run.frames < cfg.max_frames, "the run went on to its budget instead of stopping"
    assert run.cpu_s > 0 and run.fps > 0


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
@pytest.mark.timeout(300)
def test_sweep_resumes_and_measures_a_changed_setting_again(tmp_path):
    path = tmp_path / "s.toml"
    text = ("[sweep]\ntasks = ['M1S1:1.0']\nseeds = 1\neval_every = 2000\nepisodes = 4\nmax_frames = 2000\n"
            "[base.up]\nworkers = 1\nenvs_per_worker = 4\n[settings.small]\n[settings.adam.a2c]\noptimizer = 'adam'\n")
    path.write_text(text)
    out = tmp_path / "out"
    lines = []
    assert sweep.run(path, out, log=lines.append) == 0
    assert lines[0] == "run 1 of 2: small M1S1:1.0 seed 0"  # no run of the task yet to say how long
    assert re.fullmatch(r"run 2 of 2: adam M1S1:1.0 seed 0, about \d+ min", lines[2]), lines
    records = sweep.done_runs(out)
    assert [r["setting"] for r in records] == ["small", "adam"]
    assert records[1]["changes"] == {"a2c": {"optimizer": "adam"}}
    assert (out / "table.md").read_text().count("| M1S1 |") == 2 and (out / "sweep.png").stat().st_size > 0
    assert "optimizer = \"adam\"" in (out / "configs" / "adam.toml").read_text()
    assert sweep.run(path, out) == 0  # nothing left to do
    assert len(sweep.done_runs(out)) == 2
    path.write_text(text.replace("'adam'", "'rmsprop'"))
    sweep.run(path, out, only=("adam",))
    again = sweep.done_runs(out)
    assert len(again) == 3 and again[-1]["setting"] == "adam" and again[-1]["sha"] != records[1]["sha"]
    assert json.loads((out / "runs.jsonl").read_text().splitlines()[-1])["changes"] == {"a2c": {"optimizer": "rmsprop"}}


def test_a_sweep_leaves_a_run_that_would_not_fit_its_time_box(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:1.0']\nseeds = 1\n[settings.small]\n[settings.adam.a2c]\noptimizer = 'adam'\n")
    _, settings, _ = sweep.load_sweep(path)
    out = tmp_path / "out"
    out.mkdir()
    done = json.dumps({"setting": "small", "sha": settings[0].sha, "subtask": "M1S1", "seed": 0, "seconds": 600.0})
    (out / "runs.jsonl").write_text(done + "\n" + '{"setting": "ad')  # and a line torn by a kill
    lines = []
    assert sweep.run(path, out, within=0.1, log=lines.append) == 1  # 6 minutes, and a run may take 11
    assert lines == ["not starting adam M1S1:1.0 seed 0: a run may take 11 min, past the time box; "
                     "1 run left, run the same command again to go on"]
    assert (out / "runs.jsonl").read_text() == done + "\n"  # the torn line cut off, nothing run
    with pytest.raises(ValueError, match="--within must be > 0"):
        sweep.run(path, out, within=0)


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "lab" / "sweeps").glob("*.toml")),
                         ids=lambda p: p.name)
def test_every_sweep_file_holds_valid_settings(path, tmp_path):
    # A misspelt key in a sweep file would otherwise surface hours into the sweep, at its run.
    from cli import _configs
    from common.config import dump_toml

    _, settings, _ = sweep.load_sweep(path)
    for s in settings:
        config = tmp_path / f"{s.name}.toml"
        config.write_text(dump_toml(s.tables))
        _configs(config, zenoh={}, up={}, learner={}, worker={}, eval={})
