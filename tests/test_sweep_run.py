"""A resumable sweep (`[sweep] resumable = true`): runs in their own folders by tscl up and its
evaluator, cut by the time box or a kill and resumed by the same command; real processes."""

from __future__ import annotations

import hashlib
import json
import signal
import time
from pathlib import Path

import pytest

from common.runtime import run_folder
from lab.campaign import run_state
from lab.campaign.run_state import learner_rows
from lab.sweep import resumable, runner
from lab.sweep.config import Setting, load_sweep, measure_sha
from lab.sweep.results import RUNS_NAME, done_runs

# 1 worker x 4 envs on M1S1: a tiny setting. Evaluations off SCHED_IDLE (nice only), so that on a
# busy machine they keep up with training and a test ends in bounded time.
TINY = ("[sweep]\nresumable = true\ntasks = ['M1S1:1.0']\nseeds = 1\neval_every = 2000\nepisodes = 20\n"
        "max_frames = {frames}\n{extra}[base.up]\nworkers = 1\nenvs_per_worker = 4\n[base.eval]\nidle = false\n"
        "[settings.tiny]\n")
RUN = "tiny-M1S1-s0"


def sweep_file(tmp_path: Path, frames: int, extra: str = "") -> Path:
    path = tmp_path / "s.toml"
    path.write_text(TINY.format(frames=frames, extra=extra))
    return path


def test_resumable_options_are_checked_and_todays_sweeps_hash_as_before(tmp_path):
    from common.runtime.config import ConfigError

    for extra, message in (("stop_at = 0.5\n", "stop_at needs sweep.resumable = true"),
                           ("resumable = true\nstop_at = 1.5\n", "sweep.stop_at must be in (0, 1], got 1.5"),
                           ("resumable = 'yes'\n", "sweep.resumable")):
        path = tmp_path / "bad.toml"
        path.write_text(f"[sweep]\n{extra}[settings.a]\n")
        with pytest.raises((ValueError, ConfigError), match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            load_sweep(path)
    path = tmp_path / "old.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:0.5,0.8']\neval_every = 2000\nepisodes = 4\nmax_frames = 2000\n[settings.a]\n")
    bench = load_sweep(path)[0]
    # runs.jsonl of a sweep made before resumable runs existed: its records keep their measure.
    before = {"task": "M1S1:0.5,0.8", "eval_every": 2000, "episodes": 4, "max_frames": 2000}
    assert measure_sha(bench, "M1S1:0.8,0.5") == hashlib.sha256(json.dumps(before, sort_keys=True).encode()).hexdigest()[:12]
    path.write_text(path.read_text().replace("[sweep]\n", "[sweep]\nresumable = true\n"))
    resumable = load_sweep(path)[0]
    assert resumable.stop_for("M1S1:0.5,0.8") == 0.8  # by default, the highest threshold
    assert measure_sha(resumable, "M1S1:0.5,0.8") != measure_sha(bench, "M1S1:0.5,0.8")


def test_a_settings_torch_threads_are_not_part_of_what_it_is():
    a2c = {"learner": {"algo": "a2c"}, "a2c": {"lr": 1e-3}}
    same = Setting("x", a2c).sha
    # Written before threads were left out: the hash of the tables as they are.
    assert same == hashlib.sha256(json.dumps(a2c, sort_keys=True).encode()).hexdigest()[:12]
    assert Setting("x", {**a2c, "learner": {"algo": "a2c", "threads": 2}}).sha == same
    assert Setting("x", {**a2c, "worker": {"threads": 2}, "eval": {"threads": 3}}).sha == same
    assert Setting("x", {**a2c, "eval": {"idle": False, "nice": 5, "max_behind": 0}}).sha == same
    assert Setting("x", {**a2c, "learner": {"algo": "ppo", "threads": 2}}).sha != same
    assert Setting("x", {**a2c, "a2c": {"lr": 1e-3, "threads": 2}}).sha != same  # only the known speed keys
    assert Setting("x", {**a2c, "eval": {}}).sha != same  # an empty table hashes as it always did


def test_the_seconds_of_a_point_sum_the_attempts_before_the_one_that_trained_it():
    # Two attempts of 100 s and 50 s, a day apart; the learner rows give each update's wall time.
    attempts = [{"start": 1000.0, "seconds": 100.0}, {"start": 90_000.0, "seconds": 50.0}]
    rows = [(1020.0, 2000), (1090.0, 4000), (90_030.0, 6000), (90_045.0, 8000)]
    at = resumable.seconds_at(rows, attempts)
    assert at(0) == 0.0  # the initial weights
    assert at(2000) == 20.0 and at(3000) == 90.0  # the first row at or past the point's frames
    assert at(6000) == 100.0 + 30.0 and at(8000) == 145.0
    assert at(9000) == 150.0  # past the last row: the whole time


def test_a_curves_lost_points_are_the_marks_whose_first_row_at_or_past_is_a_later_marks():
    every = 250_000
    whole = [0, 250_080, 500_000, 750_160, 1_000_000]  # each mark's first weights at or past it
    assert resumable.missing_points(whole, every) == []
    # Rows from 750K on lost, then the resumed evaluator's first point on the final weights.
    assert resumable.missing_points([0, 250_080, 500_000, 2_000_000], every) == [750_000, 1_000_000, 1_250_000,
                                                                                1_500_000, 1_750_000]
    assert resumable.missing_points([250_080], every) == [0]  # the initial weights' point
    assert resumable.missing_points([], every) == []


def test_a_run_folder_of_another_setting_is_moved_aside(tmp_path):
    run_dir = tmp_path / "runs" / RUN
    run_dir.mkdir(parents=True)
    resumable.write_state(run_dir, {"setting": "tiny", "sha": "old", "measure": "m", "task": "M1S1:1.0", "seed": 0,
                                    "attempts": []})
    lines = []
    state = resumable.open_run(run_dir, {"setting": "tiny", "sha": "new", "measure": "m", "task": "M1S1:1.0", "seed": 0},
                               lines.append)
    assert state["attempts"] == [] and state["sha"] == "new" and not run_dir.exists()
    assert (tmp_path / "runs" / f"{RUN}.old-m" / resumable.STATE).exists() and "moved to" in lines[0]


def assert_continuous(out: Path, record: dict) -> None:
    """The learner and the evaluator went on from where the first attempt stopped: no restart from 0."""
    run_dir = out / record["run_dir"]
    first, second = record["attempts"]
    assert second["resumed"] and second["frames"][0] == first["frames"][1] > 0
    rows = learner_rows(run_dir / (run_folder.csv(run_folder.LEARNER_METRICS) + ".gz"), 0.0)
    frames = [f for _, f in rows]
    assert frames == sorted(set(frames)), "the learner's frames went back"
    after = [f for t, f in rows if t >= second["start"]]
    assert after and first["frames"][1] < after[0] <= first["frames"][1] + 1000  # the next update of the checkpoint's
    points = [r["frames"] for r in record["curve"]]
    assert points == sorted(set(points)), "the evaluator evaluated a point again"
    assert "resumed from" in _gunzip(run_dir / run_folder.LOGS / "learner.log.gz")
    assert record["seconds"] == pytest.approx(first["seconds"] + second["seconds"]) and first["seconds"] > 0
    assert record["fps"] == pytest.approx(record["frames"] / record["seconds"])
    for key in ("greedy", "sampled"):
        assert all(f"eval/M1S1/success_{key}" in r for r in record["curve"])
    for a in record["attempts"]:
        assert set(a["probe"]) == {"update_ms", "env_step_us"} and len(a["load_1min"]) == 2
    for name in ("eval.jsonl", "eval.csv", "config.json", "summary.json", resumable.STATE, "up.toml", "up.log.gz",
                 "learner_metrics.csv.gz"):
        assert (run_dir / name).exists(), name


def _gunzip(path: Path) -> str:
    import gzip

    return gzip.decompress(path.read_bytes()).decode()


@pytest.mark.integration
@pytest.mark.timeout(420)
def test_a_run_cut_by_the_time_box_is_resumed_by_the_same_command(tmp_path):
    from typer.testing import CliRunner

    from cli import app

    path, out = sweep_file(tmp_path, 16_000), tmp_path / "out"
    run_dir = out / "runs" / RUN

    def clock():  # the time box is over once the run has trained a little: a cut mid-way, whatever the machine's speed
        return time.monotonic() + (1e6 if run_state.frames_so_far(run_dir) >= 2000 else 0.0)

    lines = []
    assert runner.run(path, out, within=1.0, clock=clock, log=lines.append) == 1
    assert any("stopped by the time box" in line and "run the same command again" in line for line in lines), lines
    state = resumable.read_state(run_dir)
    [cut] = state["attempts"]
    assert cut["ended"] == "time box" and 2000 <= cut["frames"][1] < 16_000 and cut["cpu_s"] > 0
    assert (run_dir / run_folder.CHECKPOINT).exists() and not (out / RUNS_NAME).exists()
    shown = CliRunner().invoke(app, ["progress", str(out), "--sweep", str(path)])
    assert shown.exit_code == 0, shown.output
    assert "sweep: 0 of 1 runs finished, 1 part-trained" in shown.output
    assert f"{RUN}: {cut['frames'][1]:,} of 16,000 frames, 1 attempt," in shown.output
    if resumable.eval_rows(run_dir):  # the curves show the part-trained run, as such
        assert "tiny (part-trained)" in (out / "curves.md").read_text()

    lines = []
    assert runner.run(path, out, within=1.0, log=lines.append) == 0, lines
    [record] = done_runs(out)
    assert record["ended"] == "max_frames" and record["frames"] >= 16_000 and record["curve"][-1]["frames"] >= 16_000
    assert [a["ended"] for a in record["attempts"]] == ["time box", "max_frames"]
    assert record["cpu_s"] == pytest.approx(sum(a["cpu_s"] for a in record["attempts"])) and record["cpu_unmeasured_attempts"] == 0
    assert record["missing_points"] == []  # no mark lost across the cut
    assert_continuous(out, record)
    assert "| tiny |" in (out / "table.md").read_text() and "part-trained" not in (out / "curves.md").read_text()
    shown = CliRunner().invoke(app, ["progress", str(out), "--sweep", str(path)])
    assert "sweep: 1 of 1 runs finished, 0 part-trained" in shown.output, shown.output


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_run_stops_once_its_sampled_success_reaches_stop_at(tmp_path):
    # 50 episodes of an untrained policy on M1S1 hold at least one success (about 15% each; none in
    # 50 has odds of 3 in 10,000): 2% is reached at the first points, long before a budget of 10M.
    path = tmp_path / "s.toml"
    path.write_text(TINY.format(frames=10_000_000, extra="stop_at = 0.02\n").replace("episodes = 20", "episodes = 50")
                    .replace("M1S1:1.0", "M1S1:0.9"))
    out = tmp_path / "out"
    # What an attempt killed before its first checkpoint left (the machine went down with it): the
    # run starts afresh, without its rows or its attempt.
    bench, [tiny], _, _ = load_sweep(path)
    run_dir = out / "runs" / RUN
    run_dir.mkdir(parents=True)
    (run_dir / "learner_metrics.jsonl").write_text(json.dumps({"version": 50, "frames": 5000, "time": 1.0}) + "\n")
    resumable.write_state(run_dir, {"setting": "tiny", "sha": tiny.sha, "measure": measure_sha(bench, "M1S1:0.9"),
                                    "task": "M1S1:0.9", "seed": 0, "attempts": [
                                        {"start": 1.0, "seconds": 9.0, "frames": [0, 5000], "cpu_s": 9.0, "ended": "time box"}]})
    lines = []
    assert runner.run(path, out, log=lines.append) == 0, lines
    assert any("starts afresh" in line for line in lines), lines
    [record] = done_runs(out)
    assert record["ended"] == "stop_at" and record["frames"] < 1_000_000
    first = learner_rows(run_dir / "learner_metrics.csv.gz", 0.0)[0]
    assert first[1] < 1000 and first[0] > 1.0  # from frame 0, this attempt's
    successes = [r["eval/M1S1/success_sampled"] for r in record["curve"]]
    assert max(successes) >= 0.02 and record["reached"] == {"0.9": None}
    assert [a["ended"] for a in record["attempts"]] == ["stop_at"]
    assert "ended at stop_at" in lines[-1]


@pytest.mark.integration
@pytest.mark.timeout(420)
def test_a_killed_sweeps_run_checkpoints_and_is_resumed(procs, tmp_path):
    from common.runtime.folder_lock import held_by_another
    from tests.conftest import wait_for

    path, out = sweep_file(tmp_path, 24_000), tmp_path / "out"
    run_dir = out / "runs" / RUN
    p = procs.start("sweep", str(path), "--out", str(out), name="sweep")
    wait_for(lambda: run_state.frames_so_far(run_dir) >= 2000, 180, what="the run training")
    p.send_signal(signal.SIGKILL)  # the sweep command alone: its tscl up gets the parent-death signal
    p.wait(10)
    wait_for(lambda: held_by_another(run_dir) is None, 90, what="the killed sweep's tscl up to checkpoint and exit")
    assert (run_dir / run_folder.CHECKPOINT).exists()
    [open_attempt] = resumable.read_state(run_dir)["attempts"]
    assert open_attempt["seconds"] is None  # the killed command could not close it
    lines = []
    assert runner.run(path, out, log=lines.append) == 0, lines
    [record] = done_runs(out)
    killed, resumed = record["attempts"]
    assert killed["ended"] == "the sweep command was killed" and killed["cpu_s"] is None and killed["frames"][1] < 24_000
    assert resumed["ended"] == "max_frames" and record["cpu_unmeasured_attempts"] == 1
    assert record["cpu_s"] == pytest.approx(resumed["cpu_s"])
    assert_continuous(out, record)


def test_a_part_trained_runs_resume_state_is_committed_and_its_scratch_is_not():
    # A session may get a fresh clone on another machine: what resumes a run must be in git.
    import shutil
    import subprocess

    root = Path(__file__).resolve().parents[1]
    if shutil.which("git") is None or not (root / ".git").exists():
        pytest.skip("not a git clone")
    run = "results/some-sweep/runs/recipe-M3S3-s0"
    paths = {f"{run}/{name}": kept for name, kept in (
        ("checkpoint.pt", True), ("learner_metrics.csv", True), ("eval_pending/5000.msgpack", True),
        ("eval.jsonl", True), ("logs/learner.log", True), ("sweep_run.json", True),
        (".checkpoint.pt.1-2.tmp", False), ("eval_pending/.5000.msgpack.1-2.tmp", False), (".lock", False),
        ("tb/events.out", False), ("learner_metrics.jsonl", False))}
    paths["results/scale1/teacher/run/checkpoint.pt"] = False  # outside a sweep's runs: an experiment's
    ignored = subprocess.run(["git", "check-ignore", "--no-index", "--stdin"], input="\n".join(paths), cwd=root,
                             capture_output=True, text=True).stdout.split()
    assert {p for p, kept in paths.items() if not kept} == set(ignored)


def test_a_fresh_clone_knows_a_runs_frames_from_its_committed_learner_rows(tmp_path):
    # learner_metrics.jsonl is not committed; the CSV of the same rows is (gzipped once the run is finished).
    import gzip

    table = b"version,frames,counts/episodes_trained\n1,2560,3\n2,5120,9\n3,51"  # the last row torn by a kill
    assert run_state.frames_so_far(tmp_path) == 0
    (tmp_path / "learner_metrics.csv.gz").write_bytes(gzip.compress(table))
    assert run_state.frames_so_far(tmp_path) == 5120
    (tmp_path / "learner_metrics.csv").write_bytes(table[:-4] + b"3,7680,12\n")  # a part-trained run's, whole
    assert run_state.frames_so_far(tmp_path) == 7680
    (tmp_path / "learner_metrics.jsonl").write_text('{"frames": 10240}\n')  # the live log, where there is one
    assert run_state.frames_so_far(tmp_path) == 10240


@pytest.mark.integration
@pytest.mark.timeout(420)
def test_a_sweep_on_a_larger_budget_continues_another_sweeps_finished_run(tmp_path):
    short = tmp_path / "short"
    assert runner.run(sweep_file(tmp_path, 4000), short, log=lambda _: None) == 0
    source = short / "runs" / RUN
    before = {p.name: p.read_bytes() for p in source.iterdir() if p.is_file()}
    path, out = tmp_path / "long.toml", tmp_path / "long"
    path.write_text(TINY.format(frames=8000, extra=f"continue_from = '{short}'\n"))
    lines = []
    assert runner.run(path, out, log=lines.append) == 0, lines
    assert any(f"continues {source} from its 4,000 frames" in line for line in lines), lines
    [record] = done_runs(out)
    assert record["ended"] == "max_frames" and record["frames"] >= 8000 and record["curve"][-1]["frames"] >= 8000
    # The short run's attempt is the long run's first: its frames and seconds count, and it goes on from them.
    assert [a["ended"] for a in record["attempts"]] == ["max_frames", "max_frames"]
    assert_continuous(out, record)
    assert resumable.read_state(out / "runs" / RUN)["continued_from"] == {
        "dir": str(source), "measure": resumable.read_state(source)["measure"], "frames": 4000}
    assert {p.name: p.read_bytes() for p in source.iterdir() if p.is_file()} == before  # the source is left as it was


def test_only_the_same_run_on_a_smaller_budget_finished_there_is_continued(tmp_path):
    short = tmp_path / "short"
    source = short / "runs" / RUN
    source.mkdir(parents=True)
    (source / run_folder.RUN_CONFIG).write_text("[up]\nframes = 4000\n")
    path = tmp_path / "long.toml"
    path.write_text(TINY.format(frames=8000, extra=f"continue_from = '{short}'\n"))
    bench, [setting], _, _ = load_sweep(path)
    task = bench.tasks[0]
    what = {"setting": "tiny", "sha": setting.sha, "measure": measure_sha(bench, task), "task": task, "seed": 0}
    short_measure = measure_sha(load_sweep(sweep_file(tmp_path, 4000))[0], task)
    lines = []
    for state, said in (({**what, "sha": "another", "measure": short_measure}, "another setting or measure"),
                        ({**what, "measure": "another"}, "another setting or measure"),
                        ({**what, "measure": short_measure}, "did not end at its budget (4,000 frames)")):
        resumable.write_state(source, {**state, "attempts": []})
        assert not resumable.continue_run(tmp_path / "long" / "runs" / RUN, what, setting.tables, bench, lines.append)
        assert said in lines[-1] and "starts afresh" in lines[-1]
    decaying = {**setting.tables, "a2c": {"entropy_schedule": "linear", "entropy_coef_end": 0.001}}
    assert not resumable.continue_run(tmp_path / "long" / "runs" / RUN, what, decaying, bench, lines.append)
    assert "its schedules run over the budget" in lines[-1]
    assert not (tmp_path / "long").exists()


@pytest.mark.parametrize("extra, message", [
    ("continue_from = 'x'\n", "sweep.continue_from needs sweep.resumable = true"),
    ("resumable = true\ncontinue_from = 'nowhere'\n", "sweep.continue_from must be a resumable sweep's --out folder (with runs/); 'nowhere' has none"),
])
def test_a_bad_continue_from_is_refused_naming_it(tmp_path, extra, message):
    path = tmp_path / "bad.toml"
    path.write_text(f"[sweep]\n{extra}[settings.a]\n")
    with pytest.raises(ValueError) as caught:
        load_sweep(path)
    assert message in str(caught.value)
