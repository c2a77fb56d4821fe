"""tscl experiment: suite definitions, run configs, resumability, and a tiny suite end to end."""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
import tomllib

import pytest
from typer.testing import CliRunner

from cli import app
from common.runtime import run_folder
from common.curricula.config import CurriculumConfig
from lab.analysis import analysis_plan
from lab.campaign import experiment as ex
from lab.campaign import run_state, same_run, suites
from lab.campaign.time_box import Pace
from services import settings
from tests.conftest import FakeClock, alive, children_of, wait_for

B = ["M1S1", "M2S1", "M2S2", "M3S2", "M3S3"]


def names(suite, scale=1.0):
    return [c.name for c in suites.conditions(suite, scale)]


def by_name(suite, scale=1.0):
    return {c.name: c.curriculum for c in suites.conditions(suite, scale)}


def test_every_suite_starts_with_the_baseline():
    for suite in suites.SUITES:
        assert suites.conditions(suite)[0].curriculum == {"name": "target"}


def test_trajectory_suite_is_a_b_c_regular_at_the_default_pacing():
    assert names("trajectory") == ["baseline", "A", "B", "C"]
    cur = by_name("trajectory")
    for t in "ABC":
        assert cur[t] == {"name": "manual", "trajectory": t, "pacing": 500_000, "ordering": "regular"}


def test_pacing_suite_is_b_with_300k_to_600k_per_subtask():
    assert names("pacing") == ["baseline", "pace300K", "pace400K", "pace500K", "pace600K"]
    cur = by_name("pacing")
    assert [cur[f"pace{k}K"]["pacing"] for k in (300, 400, 500, 600)] == [300_000, 400_000, 500_000, 600_000]
    assert {c["trajectory"] for n, c in cur.items() if n != "baseline"} == {"B"}


def test_ordering_suite_is_b_regular_anti_random():
    cur = by_name("ordering")
    assert names("ordering") == ["baseline", "regular", "anti", "random"]
    assert [cur[o]["ordering"] for o in ("regular", "anti", "random")] == ["regular", "anti", "random"]
    assert {cur[o]["trajectory"] for o in ("regular", "anti", "random")} == {"B"}


def test_teacher_suite_hands_over_where_manual_b_starts_its_target_segment():
    cur = by_name("teacher")
    assert names("teacher") == ["baseline", "manualB", "online", "window", "sampling", "uniform"]
    for t in ("online", "window", "sampling", "uniform"):
        assert cur[t] == {"name": t, "teacher_frames": 2_000_000}
    assert cur["manualB"]["trajectory"] == "B" and 4 * cur["manualB"]["pacing"] == 2_000_000


def test_the_teacher_suites_extra_condition_is_the_window_teacher_as_the_tscl_code_ran_it_on_minecraft(tmp_path):
    assert "windowMC" not in names("teacher") and [c.name for c in suites.conditions("teacher", extra=True)][-1] == "windowMC"
    expect = {"name": "window", "teacher_frames": 2_000_000, "window_frames": 10_000, "alpha": 1.0, "epsilon": 0.1,
              "use_abs": True}
    assert suites.conditions("teacher", extra=True)[-1].curriculum == expect
    (spec,) = suites.plan("teacher", scale=0.01, seeds=1, only=("windowMC",), extra=True)
    assert spec.curriculum() == {**expect, "teacher_frames": 20_000, "window_frames": 100, "seed": 0}
    CurriculumConfig(**spec.curriculum())  # what the run's teacher will build
    with pytest.raises(ValueError, match="windowMC not in suite teacher .*; give --extra for its extra conditions"):
        suites.plan("teacher", only=("windowMC",))
    # A later command without --extra keeps the extra runs in the manifest (last), not in its conditions.
    cfg = ex.ExperimentConfig(suite="teacher", out=str(tmp_path), scale=0.01, seeds=1, extra=True)
    ex.write_manifest(cfg, suites.plan("teacher", scale=0.01, seeds=1, extra=True))
    ex.write_manifest(dataclasses.replace(cfg, extra=False), suites.plan("teacher", scale=0.01, seeds=1))
    suite = json.loads((tmp_path / "teacher" / "suite.json").read_text())
    assert [r["id"] for r in suite["runs"]][-1] == "windowMC-s0" and "windowMC" not in [c["name"] for c in suite["conditions"]]


def test_scale_multiplies_every_frame_count():
    specs = suites.plan("teacher", scale=0.01, seeds=2)
    assert {s.frames for s in specs} == {50_000} and {s.eval_every for s in specs} == {2_500}
    cur = {s.condition.name: s.curriculum() for s in specs}
    assert cur["online"]["teacher_frames"] == 20_000 and cur["manualB"]["pacing"] == 5_000
    assert by_name("pacing", 0.001)["pace300K"]["pacing"] == 300
    assert suites.plan("trajectory", scale=1.0)[0].eval_every * suites.EVAL_POINTS == suites.BUDGET == 5_000_000


def test_seeds_give_each_condition_its_runs_and_the_curriculum_seed():
    specs = suites.plan("ordering", seeds=3, first_seed=2)
    assert len(specs) == 4 * 3
    assert sorted({s.seed for s in specs}) == [2, 3, 4]
    assert len({s.id for s in specs}) == len(specs)
    assert all(s.curriculum()["seed"] == s.seed for s in specs)
    assert [s.id for s in suites.plan("ordering", seeds=1, only=("anti",))] == ["anti-s0"]
    with pytest.raises(ValueError, match="nope not in suite ordering"):
        suites.plan("ordering", only=("nope",))
    with pytest.raises(ValueError, match="suite must be one of"):
        suites.conditions("nope")


def test_manual_schedules_give_segments_and_the_handover():
    spec = {s.condition.name: s for s in suites.plan("ordering", seeds=1)}
    segments, handover = spec["regular"].schedule()
    assert [s for _, _, s in segments] == B + ["M3S3"]
    assert segments[0] == (0, 500_000, "M1S1") and segments[-1] == (2_500_000, 5_000_000, "M3S3")
    assert handover == 2_000_000  # B ends in the target itself: target training starts at its 5th segment
    segments, handover = spec["anti"].schedule()
    assert [s for _, _, s in segments][:5] == B[::-1] and handover == 2_500_000
    assert spec["baseline"].schedule() == ([(0, 5_000_000, "M3S3")], None)
    teacher = {s.condition.name: s for s in suites.plan("teacher", seeds=1)}
    assert teacher["online"].schedule() == (None, 2_000_000)


def test_every_seed_of_the_random_ordering_has_an_order_of_its_own():
    orders = [tuple(s for _, _, s in spec.schedule()[0][:5]) for spec in suites.plan("ordering", seeds=20, only=("random",))]
    assert all(sorted(o) == sorted(B) for o in orders)
    assert len(set(orders)) == len(orders)  # seeds 0 and 2 once drew the same permutation
    assert tuple(B) not in orders and tuple(B[::-1]) not in orders  # neither regular nor anti
    assert orders[0] == tuple(s for _, _, s in suites.plan("ordering", seeds=1, only=("random",))[0].schedule()[0][:5])


def test_a_run_gets_its_settings_as_a_toml_file(tmp_path):
    config = tmp_path / "user.toml"
    config.write_text("[a2c]\nlr = 0.002\n[up]\nworkers = 3\n")
    cfg = ex.ExperimentConfig(suite="teacher", out=str(tmp_path), scale=0.01, workers=1, eval_episodes=4, config=str(config))
    spec = {s.condition.name: s for s in suites.plan("teacher", scale=0.01, seeds=1)}["online"]
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    args = ex.up_args(spec, cfg, run_dir, "tcp/127.0.0.1:7000", resume=False)
    assert args == ["up", "--config", str(run_dir / run_folder.RUN_CONFIG), "--no-resume"]
    tables = tomllib.loads((run_dir / run_folder.RUN_CONFIG).read_text())
    assert tables["up"] == {"workers": 1, "run": "online-s0", "run_dir": str(run_dir), "listen": "tcp/127.0.0.1:7000",
                            "frames": 50_000, "seed": 0, "eval_every": 2500, "progress": False, "eval_episodes": 4}
    assert tables["curriculum"] == {"name": "online", "teacher_frames": 20_000} and tables["a2c"] == {"lr": 0.002}
    assert ex.up_args(spec, cfg, run_dir, "tcp/127.0.0.1:7000", resume=True)[-1] == "--resume"
    settings.check_config(run_dir / run_folder.RUN_CONFIG)  # what tscl up will accept


def write_eval_rows(run_dir, frames):
    """The evaluator's two files, eval.jsonl (the source of truth) and eval.csv, with rows at `frames`."""
    (run_dir / "eval.csv").write_text("frames,version\n" + "".join(f"{f},{i}\n" for i, f in enumerate(frames)))
    (run_dir / "eval.jsonl").write_text("".join(json.dumps({"frames": f, "version": i}) + "\n" for i, f in enumerate(frames)))


def test_a_run_is_finished_when_its_summary_shows_the_budget_and_it_is_evaluated(tmp_path):
    assert not run_state.finished(tmp_path, 100)
    write_eval_rows(tmp_path, [0, 100])
    (tmp_path / "summary.json").write_text(json.dumps({"frames": 80}))
    assert not run_state.finished(tmp_path, 100)
    (tmp_path / "summary.json").write_text(json.dumps({"frames": 120}))
    assert run_state.finished(tmp_path, 100)
    (tmp_path / "summary.json").write_text("{cut")
    assert not run_state.finished(tmp_path, 100)
    # A summary that saw no metrics (the learner had nothing left to train): its metrics file decides.
    (tmp_path / "summary.json").write_text(json.dumps({"frames": 0}))
    (tmp_path / "learner_metrics.jsonl").write_text(json.dumps({"frames": 60}) + "\n" + json.dumps({"frames": 100}) + "\n")
    assert run_state.finished(tmp_path, 100) and not run_state.finished(tmp_path, 101)
    write_eval_rows(tmp_path, [0, 60])  # the budget's evaluation is missing
    assert not run_state.finished(tmp_path, 100)


def test_manifest_lists_every_run_and_keeps_earlier_seeds(tmp_path):
    ex.write_manifest(ex.ExperimentConfig(suite="pacing", out=str(tmp_path), seeds=1),
                      suites.plan("pacing", seeds=1))
    ex.write_manifest(ex.ExperimentConfig(suite="pacing", out=str(tmp_path), seeds=1, first_seed=1),
                      suites.plan("pacing", seeds=1, first_seed=1))
    suite = json.loads((tmp_path / "pacing" / "suite.json").read_text())
    assert len(suite["runs"]) == 10 and suite["baseline"] == "baseline" and suite["budget"] == 5_000_000
    run = json.loads((tmp_path / "pacing" / "pace300K-s1" / "experiment.json").read_text())
    assert run["handover"] == 1_200_000 and run["curriculum"]["pacing"] == 300_000
    assert run["learner"]["algo"] == suite["learner"]["algo"] == "a2c" and run["learner"]["a2c"]["lr"] == 1e-3


def test_every_run_records_the_student_of_its_config(tmp_path):
    config = tmp_path / "ppo.toml"
    config.write_text('[learner]\nalgo = "ppo"\n\n[ppo]\nepochs = 2\n\n[model]\nfilm = true\n')
    ex.write_manifest(ex.ExperimentConfig(suite="trajectory", out=str(tmp_path), seeds=1, config=str(config)),
                      suites.plan("trajectory", seeds=1))
    suite = json.loads((tmp_path / "trajectory" / "suite.json").read_text())
    run = json.loads((tmp_path / "trajectory" / "baseline-s0" / "experiment.json").read_text())
    for learner in (suite["learner"], run["learner"]):
        assert learner["algo"] == "ppo" and learner["ppo"]["epochs"] == 2 and "a2c" not in learner
        assert learner["model"]["film"] is True


def _fake_finished(run_dir, record):
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / run_folder.UP_LOG).write_text("trained\n")
    (run_dir / "experiment.json").write_text(json.dumps(record))
    (run_dir / "summary.json").write_text(json.dumps({"frames": record["frames"]}))
    write_eval_rows(run_dir, [0, record["frames"]])
    (run_dir / "checkpoint.pt").write_bytes(b"weights")
    write_final(run_dir, 500)


def write_final(run_dir, episodes, subtasks=("M1S1", "M3S3")):
    r = {"episodes": episodes, "success_rate": 0.5, "mean_return": 0.4, "mean_length": 30.0}
    (run_dir / run_folder.FINAL_EVAL).write_text(json.dumps({"frames": 1, "results": {s: {"greedy": r, "sample": r} for s in subtasks}}))


def test_a_final_evaluation_counts_only_with_every_result_on_the_episodes_asked(tmp_path):
    assert not run_state.final_evaluated(tmp_path, 500) and run_state.final_evaluated(tmp_path, 0)
    write_final(tmp_path, 500)
    assert run_state.final_evaluated(tmp_path, 500) and not run_state.final_evaluated(tmp_path, 100)
    (tmp_path / run_folder.FINAL_EVAL).write_text('{"results": {"M3S3": {"greedy": {"episodes": 500}}, "M1S1": 3}}')
    assert not run_state.final_evaluated(tmp_path, 500)
    (tmp_path / run_folder.FINAL_EVAL).write_text("{cut")
    assert not run_state.final_evaluated(tmp_path, 500)


def test_a_trained_run_without_a_checkpoint_to_evaluate_is_reported_failed(tmp_path, caplog):
    cfg = ex.ExperimentConfig(suite="trajectory", out=str(tmp_path), scale=0.01, seeds=1, eval_episodes=4, plot=False,
                              only=("B",))
    spec = suites.plan("trajectory", scale=0.01, seeds=1, only=("B",))[0]
    run_dir = tmp_path / "trajectory" / "B-s0"
    _fake_finished(run_dir, same_run.run_record(spec, cfg.run_options()))
    (run_dir / run_folder.FINAL_EVAL).unlink()
    (run_dir / "checkpoint.pt").unlink()
    with caplog.at_level("ERROR"):
        assert ex.run(cfg, threading.Event()) == 1
    assert "no checkpoint.pt is left" in caplog.text


def test_runs_shared_by_suites_are_copied_not_trained_again(tmp_path):
    # Trajectory B (regular, default pacing) is the ordering suite's "regular" and the baseline is
    # in both: once trajectory ran, the ordering suite only trains anti and random.
    traj = ex.ExperimentConfig(suite="trajectory", out=str(tmp_path), scale=0.01, seeds=1, eval_episodes=4, plot=False)
    for spec in suites.plan("trajectory", scale=0.01, seeds=1):
        _fake_finished(tmp_path / "trajectory" / spec.id, same_run.run_record(spec, traj.run_options()))
    order = ex.ExperimentConfig(suite="ordering", out=str(tmp_path), scale=0.01, seeds=1, eval_episodes=4, plot=False,
                                only=("baseline", "regular"))
    assert ex.run(order, threading.Event()) == 0
    regular = tmp_path / "ordering" / "regular-s0"
    record = json.loads((regular / "experiment.json").read_text())
    assert record["condition"] == "regular" and record["copied_from"] == "trajectory/B-s0"
    assert run_state.finished(regular, 50_000) and not (regular / "checkpoint.pt").exists()
    assert run_state.finished(tmp_path / "ordering" / "baseline-s0", 50_000)
    # Re-writing the manifest keeps where the copy came from.
    ex.write_manifest(order, suites.plan("ordering", scale=0.01, seeds=1, only=("regular",)))
    assert json.loads((regular / "experiment.json").read_text())["copied_from"] == "trajectory/B-s0"
    assert (regular / "up.log.gz").exists() and not (regular / run_folder.UP_LOG).exists()  # gzipped once done
    # The ledger of the suite's analysis plan has both, under the plan written before them.
    assert {e["run"] for e in analysis_plan.ledger(tmp_path / "ordering")} == {"baseline-s0", "regular-s0"}
    assert analysis_plan.read_plan(tmp_path / "ordering").seen_before == ()


def test_a_finished_run_keeps_its_record_and_one_trained_otherwise_is_refused(tmp_path):
    cfg = ex.ExperimentConfig(suite="ordering", out=str(tmp_path), scale=0.01, seeds=1, eval_episodes=4, plot=False)
    specs = suites.plan("ordering", scale=0.01, seeds=1)
    for spec in specs:
        _fake_finished(tmp_path / "ordering" / spec.id, same_run.run_record(spec, cfg.run_options()))
    more = dataclasses.replace(cfg, eval_episodes=8)  # a later command evaluates new runs on more episodes
    ex.write_manifest(more, specs)
    assert json.loads((tmp_path / "ordering" / "anti-s0" / "experiment.json").read_text())["options"]["eval_episodes"] == 4
    random = tmp_path / "ordering" / "random-s0" / "experiment.json"
    record = json.loads(random.read_text())
    random.write_text(json.dumps({**record, "segments": record["segments"][::-1]}))  # an order drawn otherwise
    with pytest.raises(ValueError, match="random-s0 is a finished run trained otherwise \\(segments differ"):
        ex.write_manifest(more, specs)


def test_a_finished_run_of_another_student_is_refused_when_tscl_ups_defaults_changed(tmp_path):
    cfg = ex.ExperimentConfig(suite="ordering", out=str(tmp_path), scale=0.01, seeds=1, eval_episodes=4, plot=False,
                              only=("anti",))
    (spec,) = suites.plan("ordering", scale=0.01, seeds=1, only=("anti",))
    # Trained as PPO with no --config (had the default been PPO then); this command's student is A2C.
    _fake_finished(tmp_path / "ordering" / "anti-s0", {**same_run.run_record(spec, cfg.run_options()), "learner": {"algo": "ppo"}})
    with pytest.raises(ValueError, match=r"anti-s0 is a finished run trained otherwise \(learner"):
        ex.write_manifest(cfg, [spec])


def test_runs_differing_in_seed_frames_curriculum_or_options_are_not_the_same_run(tmp_path):
    cfg = ex.ExperimentConfig(suite="trajectory", out=str(tmp_path), scale=0.01, seeds=1, eval_episodes=4)
    spec = {s.condition.name: s for s in suites.plan("trajectory", scale=0.01, seeds=1)}["B"]
    record = same_run.run_record(spec, cfg.run_options())
    _fake_finished(tmp_path / "trajectory" / "B-s0", record)
    here = tmp_path / "ordering" / "regular-s0"
    assert same_run.equivalent_run(tmp_path, record, tmp_path / "trajectory" / "B-s0", 500) is None  # not itself
    changed = [{**record, "seed": 1}, {**record, "frames": 60_000}, {**record, "curriculum": {**record["curriculum"], "ordering": "anti"}},
               {**record, "options": {**record["options"], "workers": 3}},
               {**record, "segments": record["segments"][::-1]}]
    assert all(same_run.equivalent_run(tmp_path, r, here, 500) is None for r in changed)
    assert same_run.equivalent_run(tmp_path, record, here, 500) == tmp_path / "trajectory" / "B-s0"
    # Episodes per evaluation point change what is measured, not what is trained.
    more_episodes = {**record, "options": {**record["options"], "eval_episodes": 8}}
    assert same_run.equivalent_run(tmp_path, more_episodes, here, 500) == tmp_path / "trajectory" / "B-s0"
    same_run.copy_run(tmp_path / "trajectory" / "B-s0", here, more_episodes)
    assert json.loads((here / "experiment.json").read_text())["options"]["eval_episodes"] == 4  # as it was evaluated
    assert same_run.equivalent_run(tmp_path, record, here, 100) is None  # its final evaluation is on 500 episodes
    # The student, where both records have one (runs finished before it was recorded have none).
    assert same_run.training_differences({**record, "learner": {"algo": "a2c"}}, {**record, "learner": {"algo": "ppo"}}) == ["learner"]
    assert same_run.training_differences(record, {**record, "learner": {"algo": "ppo"}}) == []
    write_eval_rows(tmp_path / "trajectory" / "B-s0", [0])  # not finished
    assert same_run.equivalent_run(tmp_path, record, here, 500) is None


@pytest.mark.parametrize("args, message", [
    (["nope"], "SUITE one of trajectory, pacing, ordering, teacher"),
    (["trajectory=x"], "suite must be SUITE or SUITE=SEEDS"),
    (["trajectory=5", "teacher=0"], "got 'teacher=0'"),
    (["trajectory", "pacing", "--only", "B"], "B not in suite pacing"),  # every suite is checked before any runs
    (["pacing", "--jobs", "0"], "--jobs must be >= 1"),
    (["pacing", "--scale", "0"], "--scale must be a finite number > 0"),
    (["pacing", "--only", "X"], "X not in suite pacing"),
    (["pacing", "--within", "0"], "--within must be > 0 hours"),
    (["teacher", "--only", "windowMC"], "give --extra for its extra conditions"),
])
def test_bad_experiment_input_is_one_line_and_status_2(args, message, tmp_path):
    result = CliRunner().invoke(app, ["experiment", *args, "--out", str(tmp_path)])
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output


TINY = ["--scale", "0.001", "--seeds", "1", "--workers", "1", "--envs-per-worker", "4", "--eval-episodes", "2",
        "--final-episodes", "3"]


@pytest.mark.integration
@pytest.mark.timeout(480)
def test_a_tiny_suite_is_time_boxed_then_finished_then_skipped_and_shared_with_the_next_suite(procs, tmp_path):
    # The commands a user gives, in order, on one folder (one test, so the runs train once).
    out = tmp_path / "exp"
    suite_dir = out / "ordering"
    args = ["ordering", "--out", str(out), *TINY, "--only", "baseline", "--only", "anti"]
    # 1. A box of a second: the first run starts (nothing is measured yet), the second would not fit.
    p = procs.start("experiment", *args, "--jobs", "1", "--within", "0.0003", "--no-plot", name="boxed")
    assert p.wait(200) == 1, procs.log(p)
    assert "not starting anti-s0" in procs.log(p) and "1 runs left out of the time box (anti-s0)" in procs.log(p)
    assert run_state.finished(suite_dir / "baseline-s0", 5000) and not (suite_dir / "anti-s0" / "up.log").exists()
    # 2. The same command without the box trains what is left, and plots the suite.
    p = procs.start("experiment", *args, "--jobs", "2", name="rest")
    assert p.wait(200) == 0, procs.log(p)
    assert "1 already done" in procs.log(p) and procs.log(p).count("started ") == 1
    budget = 5000
    for rid in ("baseline-s0", "anti-s0"):
        run = suite_dir / rid
        assert json.loads((run / "summary.json").read_text())["frames"] >= budget
        config = json.loads((run / "config.json").read_text())
        assert config["up"]["eval_every"] == 250 and config["teacher"]["curriculum"]["seed"] == 0
        rows = (run / "eval.csv").read_text().splitlines()
        frames = [int(r.split(",")[0]) for r in rows[1:]]
        assert frames[0] == 0 and frames[-1] >= budget and frames == sorted(set(frames)), frames
        assert len(frames) == 21  # frame 0 and every budget/20
        assert (run / "teacher_decisions.jsonl").stat().st_size > 0
        assert (run / "learner_metrics.csv").exists() and (run / "experiment.json").exists()
        final = json.loads((run / run_folder.FINAL_EVAL).read_text())
        assert final["frames"] >= budget and len(final["results"]) == 9 and run_state.final_evaluated(run, 3) and final["cpu_s"] > 0
    decisions = [json.loads(line) for line in (suite_dir / "anti-s0" / "teacher_decisions.jsonl").read_text().splitlines()]
    anti = B[::-1] + ["M3S3"]  # B backwards, 500 frames each, then the target
    assert decisions and all(d["subtask"] == anti[min(d["frames"] // 500, 5)] for d in decisions), decisions
    for name in ("ordering_curves.png", "ordering_segments.png", "ordering_results.md"):
        assert (suite_dir / name).stat().st_size > 0, name
    assert "B anti" in (suite_dir / "ordering_results.md").read_text()
    # 3. Everything of the suite is done, so nothing starts; a suite given after it copies the run they share.
    p = procs.start("experiment", "ordering=1", "trajectory", "--out", str(out), *TINY, "--only", "baseline", "--no-plot",
                    name="campaign")
    assert p.wait(120) == 0, procs.log(p)
    log = procs.log(p)
    assert "campaign: ordering (1 seed), trajectory (1 seed), in this order" in log
    assert log.index("suite ordering:") < log.index("suite trajectory:")
    assert "1 already done" in log and "started" not in log
    copied = out / "trajectory" / "baseline-s0"
    assert json.loads((copied / "experiment.json").read_text())["copied_from"] == "ordering/baseline-s0"
    assert run_state.finished(copied, 5000) and run_state.final_evaluated(copied, 3)


@pytest.mark.integration
@pytest.mark.timeout(360)
def test_a_run_stopped_then_killed_mid_way_ends_like_an_uncut_one(procs, tmp_path):
    # Stopped once with SIGTERM (tscl up checkpoints), then killed: a session's end kills every
    # process at once, so SIGKILL to the whole tree (experiment, tscl up, router, learner,
    # workers, teacher, evaluator); each time the same command again.
    # An uncut run of it ends at exactly 10,000 frames (one worker of 4 envs trains 20 frames a round)
    # with an evaluation at each 500-frame mark and the A schedule's decisions: so must this one.
    args = ["trajectory", "--scale", "0.002", "--seeds", "1", "--workers", "1", "--envs-per-worker", "4",
            "--eval-episodes", "2", "--final-episodes", "2", "--only", "A", "--no-plot"]
    run = tmp_path / "cut" / "trajectory" / "A-s0"
    p = procs.start("experiment", *args, "--out", str(tmp_path / "cut"), name="first")
    for frames, sig in ((2000, signal.SIGTERM), (6000, signal.SIGKILL)):
        wait_for(lambda: run_state.frames_so_far(run) >= frames or p.poll() is not None, 150, what="some training")
        assert p.poll() is None, procs.log(p)
        if sig == signal.SIGTERM:
            assert procs.stop(p, sig, timeout=90) == 1 and "interrupted" in procs.log(p), procs.log(p)
        else:
            procs.stop(p, sig)
        assert (run / "checkpoint.pt").exists() and not run_state.finished(run, 10_000)
        p = procs.start("experiment", *args, "--out", str(tmp_path / "cut"), name=f"after-{sig.name}")
    assert p.wait(200) == 0, procs.log(p)
    assert "resuming" in procs.log(p) and (run / "logs" / "learner.log").read_text().count("resumed from") == 2
    assert not any((run / "eval_pending").iterdir())
    # Each mark (every 500 frames) is evaluated on the first weights at or past it that the
    # evaluator sees, which may be a round late: compare the marks.
    marks = [int(r.split(",")[0]) // 500 for r in (run / "eval.csv").read_text().splitlines()[1:]]
    assert marks == list(range(21)), marks
    assert json.loads((run / "summary.json").read_text())["frames"] == 10_000
    assert json.loads((run / run_folder.FINAL_EVAL).read_text())["frames"] == 10_000
    # The curriculum after the kill is the one of the uncut run: the same subtask at every frame.
    decisions = [json.loads(line) for line in (run / "teacher_decisions.jsonl").read_text().splitlines()]
    a = ["M1S1", "M2S1", "M3S1", "M3S2", "M3S3"]  # 1,000 frames each, then the target
    assert decisions and all(d["subtask"] == a[min(d["frames"] // 1000, 4)] for d in decisions), decisions


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_the_runs_of_a_killed_experiment_checkpoint_and_stop(procs, tmp_path):
    # Left running, a run would train on holding its folder, and the experiment run again would
    # find it in use and report it failed.
    run = tmp_path / "exp" / "trajectory" / "baseline-s0"
    p = procs.start("experiment", "trajectory", "--out", str(tmp_path / "exp"), *TINY, "--scale", "1",
                    "--only", "baseline", "--no-plot", name="experiment")
    wait_for(lambda: run_state.frames_so_far(run) > 0 or p.poll() is not None, 150, what="training")
    assert p.poll() is None, procs.log(p)
    (up,) = children_of(p.pid)
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    wait_for(lambda: not alive(up), 60, what="the killed experiment's tscl up to stop")
    assert "SIGTERM received, stopping" in (run / "logs" / "learner.log").read_text()


def test_the_time_box_starts_a_run_only_if_its_frames_fit_at_the_measured_rate():
    clock = FakeClock()
    assert Pace(None, clock).fits(10**9, dict) == (True, None)  # no time box
    pace = Pace(1.0, clock)  # an hour from now
    assert pace.fits(10**9, dict) == (True, None)  # no rate measured yet: it starts
    pace.start("a", 0)
    clock.t += 30
    assert pace.fits(10**9, lambda: {"a": 90_000}) == (True, None)  # a's own rate counts only after MIN_S
    clock.t += 30
    assert pace.fits(10**6, lambda: {"a": 180_000}) == (True, 10**6 / 3000)  # 3,000 frames/s so far
    pace.start("b", 1_000_000)  # resumed at 1M frames
    clock.t += 1000
    pace.finish("a", 3_180_000)  # 3M frames in 1,060 s
    pace.finish("b", 3_000_000)  # 2M frames in 1,000 s: the lower median is b's
    left = 3600 - 1060
    assert pace.fits(left * 2000, dict) == (True, left)
    fits, seconds = pace.fits(left * 2000 + 2000, dict)
    assert not fits and seconds == left + 1
    with pytest.raises(ValueError, match="--within must be > 0 hours"):
        Pace(-1)


def test_before_it_measures_a_rate_the_time_box_goes_by_the_runs_finished_before():
    clock = FakeClock()
    pace = Pace(1.0, clock, prior=[1000, 3000, 2000, 4000])
    assert pace.fits(3600 * 2000, dict) == (True, 3600)  # the lower median of the prior runs
    assert not pace.fits(3600 * 2000 + 2000, dict)[0]
    clock.t += 600  # what the log says when the run starts
    assert pace.expectation(3000 * 2000, 3000) == (
        ": 6,000,000 frames, about 50 min at 2,000 frames/s, 50 min left in the time box")
    assert pace.expectation(0, 0.0) == ": 0 frames, about 0 min, 50 min left in the time box"  # nothing left to train
    pace.start("a", 0)
    clock.t += 100
    assert pace.fits(10**6, lambda: {"a": 500_000}) == (True, 200)  # this command's own rate comes first
    assert Pace(1.0, clock, prior=[]).fits(10**12, dict) == (True, None)


def test_a_final_evaluation_is_on_idle_cpu_while_runs_train_or_are_about_to_start():
    pace = Pace(1.0)
    assert ex.training_ahead({"a": None}, [], pace)
    # A pair of runs has just ended and the next two start in the loop's next pass: still idle CPU.
    assert ex.training_ahead({}, ["b"], pace)
    assert not ex.training_ahead({}, [], pace)
    pace.held.add("b")  # the next run waits for another command: nothing trains any more
    assert not ex.training_ahead({}, ["b"], pace) and ex.training_ahead({"a": None}, ["b"], pace)


def test_a_run_started_afresh_does_not_append_to_an_earlier_attempt(tmp_path):
    # Killed before its first checkpoint (or cloned without checkpoints): its run folder holds
    # rows of an attempt that cannot be resumed, which the fresh start must not append to.
    run_dir = tmp_path / "B-s0"
    run_dir.mkdir()
    write_eval_rows(run_dir, [0, 1000])
    for name in ("summary.json", "teacher_state.json", "teacher_decisions.jsonl", "learner_metrics.csv", "config.json"):
        (run_dir / name).write_text("{}")
    for name in ("eval_pending", "tb"):
        (run_dir / name).mkdir()
        (run_dir / name / "x").write_bytes(b"x")
    (run_dir / "experiment.json").write_text("{}")
    (run_dir / "up.log").write_text("the first attempt\n")
    assert run_state.clear_attempt(run_dir)
    assert sorted(p.name for p in run_dir.iterdir()) == ["experiment.json", "up.log"]
    assert not run_state.clear_attempt(run_dir)  # nothing left to clear


def test_a_finished_runs_logs_are_gzipped_once_and_read_back_whole(tmp_path):
    import gzip

    (tmp_path / run_folder.UP_LOG).write_text("run x: 5,000 frames\n")
    (tmp_path / run_folder.FINAL_EVAL_LOG).write_text("evaluated\n")
    run_state.compress_logs(tmp_path)
    run_state.compress_logs(tmp_path)  # nothing left to do
    assert not (tmp_path / run_folder.UP_LOG).exists() and not (tmp_path / run_folder.FINAL_EVAL_LOG).exists()
    assert gzip.decompress((tmp_path / "up.log.gz").read_bytes()) == b"run x: 5,000 frames\n"
    assert gzip.decompress((tmp_path / "final_eval.log.gz").read_bytes()) == b"evaluated\n"


def test_a_log_still_appended_to_keeps_a_gzipped_copy_that_a_clone_restores(tmp_path):
    log = tmp_path / run_folder.TEACHER_DECISIONS
    log.write_text('{"subtask": "M1S1"}\n')
    run_state.compress_logs(tmp_path, (run_folder.TEACHER_DECISIONS,), keep=True)
    assert log.exists() and not run_state.restore_log(tmp_path, run_folder.TEACHER_DECISIONS)  # the log wins
    log.unlink()
    assert run_state.restore_log(tmp_path, run_folder.TEACHER_DECISIONS)
    assert log.read_text() == '{"subtask": "M1S1"}\n'
    (tmp_path / f"{run_folder.TEACHER_DECISIONS}.gz").unlink()
    log.unlink()
    assert not run_state.restore_log(tmp_path, run_folder.TEACHER_DECISIONS) and not log.exists()
