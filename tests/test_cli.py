"""Bad CLI input and config: one line naming the field and what is allowed, exit status 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import app

runner = CliRunner()
BABYAI_GRID = Path(__file__).resolve().parents[1] / "common" / "env" / "grids" / "babyai.toml"


def run(args, tmp_path=None, toml=None):
    if toml is not None:
        path = tmp_path / "c.toml"
        path.write_text(toml)
        args = [*args, "--config", str(path)]
    return runner.invoke(app, args)


@pytest.mark.parametrize(
    "args, toml, expected",
    [
        (["up"], "[learner]\nbogus = 1\n", "learner.bogus is not a known setting; known: a2c,"),
        (["up"], "[a2c]\nlr = 'fast'\n", "learner.a2c.lr must be a number; got 'fast'"),
        (["up"], "[a2c]\ngamma = 1.5\n", "A2CConfig.gamma must be in"),
        (["up"], "[up]\nworkers = 0\n", "up.workers must be in [1, 256], got 0"),
        (["up"], "[up]\nworkers = 2.5\n", "up.workers must be an integer; got 2.5"),
        (["up"], "[up]\nmode = 'fast'\n", "up.mode must be one of sync, pipelined, async; got 'fast'"),
        (["up"], "not toml [", "is not valid TOML"),
        (["up"], "[model]\nconv_channels = [1, 2]\n", "ModelConfig.conv_channels must be three integers"),
        (["up"], "[learner]\nzenoh = 3\n", "learner.zenoh must be a table; got 3"),
        (["up", "--curriculum", "manual"], "[curriculum]\nalpha = 2.0\n", "curriculum.alpha must be a number in (0, 1], got 2.0"),
        (["up", "--subtask", "M9S9"], None, "unknown subtask 'M9S9'; allowed: M1S1,"),
        (["up", "--run", "a/b"], None, "run 'a/b' is not a valid name"),
        (["up", "--frames", "0"], None, "up.frames must be >= 1, got 0"),
        (["learner", "--mode", "fast"], None, "learner.mode must be one of sync, pipelined, async"),
        (["learner", "--algo", "sarsa"], None, "learner.algo must be one of a2c, ppo or module:NAME, got 'sarsa'"),
        (["up", "--algo", "a2c"], "[ppo]\nepochs = 2\n", "[ppo] sets PPO's settings, and [learner] algo is 'a2c'"),
        (["learner", "--device", "potato"], None, "learner.device must be a torch device such as cpu, cuda"),
        (["up", "--device", "tpu"], None, "must be a torch device such as cpu, cuda"),
        (["evaluate", "x.pt", "--device", "potato"], None, "does not exist"),
        (["bench", "learn", "--task", "M1S1:1.5"], None, "thresholds in (0, 1]"),
        (["bench", "learn", "--task", "M7S1:0.5"], None, "unknown subtask 'M7S1'"),
        (["bench", "learn", "--system", "ppo"], None, "bench system 'ppo' is not one of up, torch-ac"),
        (["bench", "worker", "--frames", "0"], None, "bench.frames must be >= 1, got 0"),
        (["bench", "worker", "--subtask", "M4S1"], None, "unknown subtask 'M4S1'"),
        (["sweep", "/nonexistent/sweep.toml"], None, "sweep file /nonexistent/sweep.toml"),
        (["worker", "--connect", "foo"], None, "endpoint 'foo' is not of the form PROTOCOL/ADDRESS"),
        (["worker", "--envs", "0"], None, "worker.envs must be in [1, 4096], got 0"),
        (["teacher", "--curriculum", "nope"], None, "curriculum.name must be one of target, manual,"),
        (["teacher", "--curriculum", "manual", "--trajectory", "Z"], None, "trajectory"),
        (["teacher", "--pacing", "-5"], None, "curriculum.pacing must be an integer > 0"),
        (["evaluate", "/nonexistent/checkpoint.pt"], None, "checkpoint '/nonexistent/checkpoint.pt' does not exist"),
        (["evaluate", "x.pt", "--subtask", "Q"], None, "unknown subtask 'Q'"),
        (["evaluate", "x.pt", "--policy", "best"], None, "--policy must be greedy, sample or both, got 'best'"),
        (["visualize", "x.pt", "--out", "a.txt"], None, "--out must end in .gif or .mp4, got 'a.txt'"),
        (["visualize", "x.pt", "--out", "/nonexistent/a.gif"], None, "--out: no such directory /nonexistent"),
        (["visualize", "x.pt", "--out", "a.gif"], None, "checkpoint 'x.pt' does not exist"),
        (["visualize", "x.pt", "--out", "a.gif", "--policy", "both"], None, "--policy must be greedy or sample, got 'both'"),
        (["visualize", "x.pt", "--out", "a.gif", "--fps", "0"], None, "--fps must be in [1, 60], got 0"),
        (["visualize", "x.pt", "--out", "a.gif", "--tile-size", "4"], None, "--tile-size must be in [8, 64], got 4"),
        (["visualize", "x.pt", "--out", "a.gif", "--seed", "-1"], None, "--seed must be in [0, 2147483645]"),
        (["visualize", "x.pt", "--out", "a.gif", "--subtask", "M0S0"], None, "unknown subtask 'M0S0'"),
        (["monitor", "--run", "*"], None, "run '*' is not a valid name"),
        # A value that would be silently unused, or fail only once a run is under way:
        (["up"], "[a2cc]\nlr = 1e-3\n", "'a2cc' is not a known table; the tables are up, learner,"),
        (["up"], "[a2c]\nlr = inf\n", "learner.a2c.lr must be a finite number; got inf"),
        (["up"], "[learner]\nmode = 'async'\n", "learner.mode is set by tscl up from [up] mode; set that instead"),
        (["up"], "[worker]\nenvs = 4\n", "worker.envs is set by tscl up from [up] envs_per_worker"),
        (["up"], "[worker]\nworker_id = 'a'\n", "worker.worker_id is set by tscl up itself (w0, w1, ...); leave it out"),
        (["up"], "[zenoh]\nconnect = ['tcp/127.0.0.1:1']\n", "[zenoh] is not used by tscl up"),
        (["up"], "[env]\ngrid_file = '/missing.toml'\n", "env.grid_file: grid file /missing.toml: No such file or directory"),
        (["up"], "[worker]\ngrid_file = 'g.toml'\n", "worker.grid_file is not a known setting"),
        (["up"], f"[env]\ngrid_file = '{BABYAI_GRID}'\n",
         "env: BabyAI-GoToRedBallGrey-v0 has 7 actions and model.n_actions is 5: set [model] n_actions = 7"),
        (["up", "--subtask", "M1S1"], f"[env]\ngrid_file = '{BABYAI_GRID}'\n[model]\nn_actions = 7\n",
         "unknown subtask 'M1S1'; allowed: BabyAI-GoToRedBallGrey-v0"),
        (["up", "--trajectory", "C"], None, "--trajectory needs a teacher: give --curriculum"),
        (["up"], "[teacher]\nsave_every_s = 5.0\n", "[teacher] sets the teacher's settings, and no teacher runs"),
        (["up", "--curriculum", "online", "--pacing", "5", "--ordering", "anti"], None,
         "--pacing, --ordering set the manual curriculum's schedule; the curriculum is online"),
        (["up", "--curriculum", "manual", "--trajectory", "Z"], None, "curriculum.trajectory must be one of A, B, C, got 'Z'"),
        (["teacher", "--trajectory", "C"], None, "the curriculum is target (give --curriculum manual)"),
        (["up"], "[curriculum]\nname = 'manual'\nadvance_at = 1.5\n", "curriculum.advance_at must be None or a number in (0, 1], got 1.5"),
        (["up"], "[curriculum]\nname = 'online'\npacing = 5\nadvance_at = 0.9\n",
         "[curriculum] pacing, [curriculum] advance_at set the manual curriculum's schedule; the curriculum is online"),
        (["teacher"], "[curriculum]\nname = 'sampling'\nadvance_window = 5\n",
         "[curriculum] advance_window sets the manual curriculum's schedule; the curriculum is sampling"),
        (["experiment", "trajectory"], "[learner]\nseed = 3\n", "learner.seed is set by tscl up from [up] seed"),
        (["bench", "learn"], "[a2c]\nlrr = 1\n", "learner.a2c.lrr is not a known setting"),
        (["bench", "learn", "--out", "/nonexistent/runs.jsonl"], None, "No such file or directory: '/nonexistent/runs.jsonl'"),
        (["bench", "train", "--out", "/nonexistent/t.jsonl"], None, "No such file or directory: '/nonexistent/t.jsonl'"),
        (["env", "demo", "--grid", "."], None, "grid file .: Is a directory"),
        (["worker", "--connect", "tcp/1.2.3.4:99999"], None, "endpoint 'tcp/1.2.3.4:99999' must end in HOST:PORT with a port in 1..65535"),
        (["worker", "--connect", "tcp/"], None, "endpoint 'tcp/' is not of the form PROTOCOL/ADDRESS"),
        (["worker", "--zenoh-config", "/missing.json5"], None, "zenoh.config_file /missing.json5: No such file or directory"),
        (["experiment", "trajectory", "--mode", "fast"], None, "up.mode must be one of sync, pipelined, async; got 'fast'"),
        (["experiment", "trajectory", "--workers", "0"], None, "up.workers must be in [1, 256], got 0"),
        (["experiment", "trajectory", "--scale", "inf"], None, "--scale must be a finite number > 0, got inf"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, toml, expected):
    result = run(args, tmp_path, toml)
    assert result.exit_code == 2, result.output
    err = result.stderr if result.stderr_bytes is not None else result.output
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert expected in lines[0]
    assert "Traceback" not in result.output


def test_a_curriculum_in_the_teachers_table_starts_a_teacher_as_a_curriculum_table_does(tmp_path):
    from services.settings import teacher_runs

    path = tmp_path / "c.toml"
    for text, runs in (("[teacher]\ncurriculum = {name = 'manual'}\n", True), ("[curriculum]\nname = 'online'\n", True),
                       ("[a2c]\nlr = 1e-3\n", False)):
        path.write_text(text)
        assert teacher_runs(path, None) is runs, text
        assert teacher_runs(path, "online") is True
    assert teacher_runs(None, None) is False


def test_a_zenoh_config_that_is_not_json5_is_one_line(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "client", bad')
    result = run(["worker", "--zenoh-config", str(path)])
    assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
    assert f"error: zenoh.config_file {path}: " in result.output and ".rs:" not in result.output


@pytest.mark.parametrize("content", [b"", b"junk", b"PK\x03\x04 not a zip"])
def test_evaluating_a_file_that_is_no_checkpoint_is_one_line(tmp_path, content):
    path = tmp_path / "x.pt"
    path.write_bytes(content)
    result = run(["evaluate", str(path)])
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert f"error: {path} is not a checkpoint of tscl's learner" in result.output
    result = run(["evaluate", str(path), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "is a folder; give the path of a JSON file" in result.output, result.output


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has a CUDA device")
def test_a_device_this_machine_lacks_is_named(tmp_path):
    for args in (["learner", "--device", "cuda"], ["up", "--device", "cuda:0"]):
        result = run(args, tmp_path)
        assert result.exit_code == 2 and "but this machine has no such device" in result.output, result.output


def test_a_bad_sweep_setting_is_named(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[sweep]\nepisodes = 10\nbogus = 1\n[settings.a]\n")
    result = run(["sweep", str(path)])
    assert result.exit_code == 2 and "[sweep] bogus: not known" in result.output, result.output
    path.write_text("[sweep]\nepisodes = 10\n")
    result = run(["sweep", str(path)])
    assert result.exit_code == 2 and "has no [settings.NAME] table" in result.output, result.output


def test_missing_config_file(tmp_path):
    result = runner.invoke(app, ["up", "--config", str(tmp_path / "nope.toml")])
    assert result.exit_code == 2 and "does not exist" in result.output


def test_help_of_every_command():
    for cmd in (["up"], ["router"], ["learner"], ["worker"], ["teacher"], ["monitor"], ["evaluate"], ["visualize"], ["env", "demo"], ["bench", "env"]):
        result = runner.invoke(app, [*cmd, "--help"])
        assert result.exit_code == 0, (cmd, result.output)
        assert "Usage" in result.output


@pytest.mark.parametrize(
    "cmd, shown",
    [(["sweep"], "[settings.NAME.TABLE]"), (["bench", "train"], "[x<envs per worker>]")],
)
def test_help_shows_square_brackets_as_written(cmd, shown):
    # Rich markup would take "[sweep]" for a style tag and drop it from the help.
    result = runner.invoke(app, [*cmd, "--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert shown in result.output


def test_evaluating_a_checkpoint_of_another_model_names_the_config(tmp_path):
    import json

    from common.rl.model import ACModel, ModelConfig
    from common.runtime.checkpoint import save_torch

    # A checkpoint written before checkpoints kept their model's options: --config says the model.
    path = tmp_path / "old.pt"
    save_torch(path, {"model": ACModel(ModelConfig(use_memory=True, memory_size=16)).state_dict(), "version": 3,
                      "frames": 100})
    result = run(["evaluate", str(path), "--episodes", "1"])
    assert result.exit_code == 2 and "holds another model than the [model] config given" in result.output, result.output
    assert "memory_rnn" in result.output and "Traceback" not in result.output
    (tmp_path / "m.toml").write_text("[model]\nuse_memory = true\nmemory_size = 16\n")
    result = run(["evaluate", str(path), "--episodes", "1", "--subtask", "M1S1", "--config", str(tmp_path / "m.toml"),
                  "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output.strip().splitlines()[-1])
    assert report["frames"] == 100 and report["results"]["M1S1"]["sample"]["episodes"] == 1


def test_a_checkpoint_says_its_model(tmp_path):
    import json

    from common.agent.training import Trainer, save_snapshot
    from common.rl.a2c import A2CConfig
    from common.rl.model import ACModel, ModelConfig

    cfg = ModelConfig(film=True, use_memory=True, memory_size=16)
    snapshot = save_snapshot(tmp_path / "snapshots", ACModel(cfg), version=3, frames=100)
    learners = Trainer(cfg, A2CConfig()).save(tmp_path)
    for path in (snapshot, learners):
        result = run(["evaluate", str(path), "--episodes", "1", "--subtask", "M1S1", "--json"])  # no --config
        assert result.exit_code == 0, result.output
        assert json.loads(result.output.strip().splitlines()[-1])["results"]["M1S1"]["greedy"]["episodes"] == 1
    result = run(["evaluate", str(snapshot), "--episodes", "1", "--subtask", "M1S1", "--json", "--policy", "sampled"])
    assert result.exit_code == 0, result.output
    assert list(json.loads(result.output.strip().splitlines()[-1])["results"]["M1S1"]) == ["sample"]


def test_a_checkpoint_with_a_bad_model_config_is_refused(tmp_path):
    from common.rl.model import ACModel, ModelConfig
    from common.runtime.checkpoint import save_torch

    path = tmp_path / "bad.pt"
    save_torch(path, {"model": ACModel(ModelConfig()).state_dict(), "model_config": {"film": "yes"}, "version": 0,
                      "frames": 0})
    result = run(["evaluate", str(path), "--episodes", "1"])
    assert result.exit_code == 2 and "is not a checkpoint of tscl's learner" in result.output, result.output
    assert "model.film" in result.output and "Traceback" not in result.output


def test_resuming_with_another_model_is_refused_before_anything_starts(tmp_path):
    from common.agent.training import Trainer
    from common.rl.a2c import A2CConfig
    from common.rl.model import ModelConfig

    path = Trainer(ModelConfig(film=True), A2CConfig()).save(tmp_path)
    before = path.read_bytes()
    result = run(["up", "--run-dir", str(tmp_path), "--resume", "--frames", "1000"])  # the default model
    assert result.exit_code == 2, result.output
    assert "holds another model than the [model] config gives (film = True there, False here)" in result.output
    assert path.read_bytes() == before and not (tmp_path / "logs").exists()  # nothing started, nothing touched
    with pytest.raises(ValueError, match="film = True there, False here"):
        Trainer(ModelConfig(), A2CConfig()).load(path)  # what a standalone `tscl learner --resume` meets
