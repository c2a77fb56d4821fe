"""A sweep's [rank] rule: keys, ties within a margin, misses, and the per-seed test of a new default."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from lab.sweep import ranking
from lab.sweep.config import load_sweep

TASKS = {"M1S1": (0.5, 0.8), "M3S2": (0.25, 0.4)}
KEYS = ["M3S2:0.4 seconds", "M1S1:0.8 seconds", "M3S2:0.4 frames", "M3S2 end"]


def run(setting, subtask, seed, reached, end):
    """A runs.jsonl record: `reached` maps a threshold to (frames, seconds) or None."""
    return {"setting": setting, "subtask": subtask, "seed": seed, "reached": {f"{t:g}": v for t, v in reached.items()},
            "evals": [[100_000, 10.0, 0.1], [200_000, 20.0, end]]}


def m3s2(setting, per_seed, end=0.3):
    """Two seeds of M3S2: (frames, seconds) to 40% per seed, or None for a miss."""
    return [run(setting, "M3S2", s, {0.25: (1, 1.0), 0.4: v}, end) for s, v in enumerate(per_seed)]


def m1s1(setting, seconds):
    return [run(setting, "M1S1", s, {0.5: (1, 1.0), 0.8: (10, x)}, 0.9) for s, x in enumerate(seconds)]


def rule(**kw):
    return ranking.load_rule({"keys": KEYS, "tie_within": 0.1, **kw}, TASKS, ["a2c", "fast", "close", "slow", "miss"])


def test_settings_sort_by_the_first_key_and_ties_go_to_the_next():
    records = (m3s2("a2c", [(900, 500.0), (900, 540.0)]) + m1s1("a2c", [290, 300])
               + m3s2("fast", [(800, 400.0), (800, 420.0)]) + m1s1("fast", [200, 220])  # median 410 s
               + m3s2("close", [(700, 440.0), (700, 440.0)]) + m1s1("close", [100, 120])  # 440 s: within 10% of 410
               + m3s2("slow", [(600, 700.0), (600, 800.0)]) + m1s1("slow", [50, 50])
               + m3s2("miss", [(600, 300.0), None]) + m1s1("miss", [10, 10]))  # a miss is the upper median of two
    r = rule(default_against="a2c")
    vals = ranking.values(records, ["a2c", "fast", "close", "slow", "miss"], r, seeds=2)
    assert vals["fast"][r.keys[0]] == 410.0 and vals["miss"][r.keys[0]] is None
    # close ties with fast on M3S2 and wins on M1S1; a2c (520 s) is past 10% of 410 s (451).
    assert ranking.rank(vals, r) == [["close"], ["fast"], ["a2c"], ["slow"], ["miss"]]
    text = ranking.markdown(records, ["a2c", "fast", "close", "slow", "miss"], r, seeds=2)
    assert "| 1 | close | 440 | 110 | 700 | 30.0% |" in text and "| 5 | miss | not reached |" in text
    assert "Best (close) against a2c on M3S2 40% (seconds), per seed: seed 0: 440 against 500; seed 1: 440 against 540" in text
    assert "Sooner on every seed: **yes**" in text


def test_settings_tied_on_every_key_share_a_place_and_a_seed_lost_says_no():
    records = (m3s2("a2c", [(900, 300.0), (900, 560.0)]) + m1s1("a2c", [100, 100])  # median 430 s: within 10% of 400
               + m3s2("fast", [(900, 400.0), (900, 400.0)]) + m1s1("fast", [100, 100])
               + m3s2("close", [(900, 400.0), (900, 400.0)]) + m1s1("close", [100, 100]))
    r = rule(default_against="a2c")
    names = ["a2c", "fast", "close"]
    assert ranking.rank(ranking.values(records, names, r, 2), r) == [["fast", "close", "a2c"]]  # equal on the rest too
    text = ranking.markdown(records, names, r, seeds=2)
    assert [line.split(" | ")[:2] for line in text.splitlines() if line.startswith("| 1=")] == [
        ["| 1=", "fast"], ["| 1=", "close"], ["| 1=", "a2c"]]
    assert "seed 0: 400 against 300; seed 1: 400 against 560" in text and "Sooner on every seed: **no**" in text
    assert "tied with others after every key" in text
    assert not ranking.sooner(None, None) and ranking.sooner(5.0, None) and not ranking.sooner(5.0, 5.0)


def test_a_setting_is_ranked_once_every_seed_of_every_key_has_run():
    records = m3s2("fast", [(800, 400.0), (800, 420.0)]) + m1s1("fast", [200, 220]) + m1s1("slow", [1, 1])
    r = rule()
    assert list(ranking.values(records, ["fast", "slow"], r, seeds=2)) == ["fast"]
    assert "Not ranked yet (some seed of a key's task has not run): slow." in ranking.markdown(records, ["fast", "slow"], r, 2)
    assert list(ranking.values(records[:1] + records[2:], ["fast"], r, seeds=2)) == []  # one M3S2 seed only


def test_end_is_higher_first_and_ties_only_when_equal():
    r = ranking.load_rule({"keys": ["M3S2 end"]}, TASKS, ["a", "b", "c"])
    records = m3s2("a", [None, None], end=0.30) + m3s2("b", [None, None], end=0.31) + m3s2("c", [None, None], end=0.30)
    assert ranking.rank(ranking.values(records, ["a", "b", "c"], r, 2), r) == [["b"], ["a", "c"]]


def curve(setting, seed, successes):
    """An M3S2 run with these evaluations (every 250K frames), never reaching 40%."""
    return {"setting": setting, "subtask": "M3S2", "seed": seed, "reached": {"0.25": None, "0.4": None},
            "evals": [[250_000 * (i + 1), 60.0 * (i + 1), x] for i, x in enumerate(successes)]}


def test_last5_is_the_mean_of_each_seeds_last_five_points_and_the_student_must_win_by_the_margin():
    r = ranking.load_rule({"keys": ["M3S2 last5", "M3S2 end"], "default_against": "a2c", "margin": 0.05}, TASKS,
                          ["a2c", "ppo", "short"])
    records = [curve("a2c", 0, [0.1, 0.2, 0.2, 0.2, 0.2, 0.2]), curve("a2c", 1, [0.2, 0.3, 0.3, 0.3, 0.3, 0.3]),
               curve("ppo", 0, [0.9, 0.2, 0.3, 0.3, 0.3, 0.3]), curve("ppo", 1, [0.3, 0.3, 0.3, 0.3, 0.4, 0.4]),
               curve("short", 0, [0.9] * 4), curve("short", 1, [0.9] * 6)]  # seed 0 has four points only
    vals = ranking.values(records, ["a2c", "ppo", "short"], r, seeds=2)
    assert vals["a2c"][r.keys[0]] == pytest.approx(0.25) and vals["ppo"][r.keys[0]] == pytest.approx(0.31)
    assert "short" not in vals  # not comparable on its last five points
    text = ranking.markdown(records, ["a2c", "ppo", "short"], r, seeds=2)
    assert "| 1 | ppo | 31.0% | 35.0% |" in text and "| 2 | a2c | 25.0% | 25.0% |" in text
    assert "Best (ppo) against a2c on M3S2 last 5 (mean): 31.0% against 25.0% (+6.0 points; the rule asks at least +5.0): **yes**" in text
    records[3] = curve("ppo", 1, [0.3] * 5 + [0.2])  # 0.28 on the mean: 3 points
    assert "(+3.0 points; the rule asks at least +5.0): **no**" in ranking.markdown(records, ["a2c", "ppo"], r, seeds=2)


@pytest.mark.parametrize("table, message", [
    ({"keys": ["M3S2:0.4 minutes"]}, "must be 'SUBTASK:THRESHOLD seconds'"),
    ({"keys": ["M3S2:0.4 end"]}, "must be 'SUBTASK:THRESHOLD seconds'"),
    ({"keys": ["M3S2 seconds"]}, "must be 'SUBTASK:THRESHOLD seconds'"),
    ({"keys": ["M3S2:0.5 seconds"]}, "names a task or threshold the sweep does not measure (M1S1:0.5,0.8, M3S2:0.25,0.4)"),
    ({"keys": ["M2S2 end"]}, "names a task or threshold"),
    ({"keys": []}, "keys must be a non-empty list"),
    ({"keys": KEYS, "tie_within": 1.5}, "tie_within must be a number in [0, 1)"),
    ({"keys": KEYS, "default_against": "nope"}, "default_against must be one of the settings (a2c, fast)"),
    ({"keys": ["M3S2:0.4 seconds"], "default_against": "a2c", "margin": 0.05}, "[rank] margin is how much the best must beat"),
    ({"keys": ["M3S2 last5"], "margin": 0.05}, "[rank] margin is how much"),
    ({"keys": ["M3S2 last5"], "default_against": "a2c", "margin": -0.1}, "margin must be a number in [0, 1)"),
    ({"keys": ["M3S2:0.4 last5"]}, "must be 'SUBTASK:THRESHOLD seconds'"),
    ({"keys": KEYS, "by": "x"}, "[rank] by: not known"),
    ("M3S2", "[rank] must be a table"),
])
def test_a_bad_rank_table_is_one_error_naming_what_is_wrong(table, message):
    with pytest.raises(ValueError) as e:
        ranking.load_rule(table, TASKS, ["a2c", "fast"])
    assert message in str(e.value)


def test_the_ppo_sweep_ranks_by_its_pre_registered_rule():
    _, settings, _, r = load_sweep("configs/sweeps/ppo.toml")
    assert [k.label for k in r.keys] == ["M3S2 40% (seconds)", "M1S1 80% (seconds)", "M3S2 40% (frames)", "M3S2 at the end"]
    assert r.tie_within == 0.1 and r.default_against == "a2c" and "a2c" in [s.name for s in settings]
    _, settings, _, r = load_sweep("configs/sweeps/m3s3-student.toml")  # issue 29's student, 5 points over A2C
    assert [k.label for k in r.keys][0] == "M3S3 last 5 (mean)" and (r.default_against, r.margin) == ("a2c", 0.05)


def test_the_ppo_combination_runs_under_the_ppo_sweeps_rule_and_reaches_m3s3_unchanged():
    ppo_bench, ppo_settings, _, ppo_rule = load_sweep("configs/sweeps/ppo.toml")
    bench, settings, _, rule = load_sweep("configs/sweeps/ppo-combo.toml")
    assert (bench, rule) == (ppo_bench, ppo_rule)
    sha, ppo_sha = {s.name: s.sha for s in settings}, {s.name: s.sha for s in ppo_settings}
    assert sha["a2c"] == ppo_sha["a2c"]  # the same A2C defaults, run again beside it
    student = {s.name: s.sha for s in load_sweep("configs/sweeps/m3s3-student.toml")[1]}
    assert student["ppo-combo"] == sha["ppo-combo"]
    assert student["ppo-best"] == ppo_sha["epochs2"]


def test_the_diagnosis_runs_stage_ones_a2c_again_and_changes_one_thing_per_setting():
    bench, settings, changes, rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    stage1_bench, stage1, _, stage1_rule = load_sweep("configs/sweeps/student.toml")
    assert (bench, rule) == (stage1_bench, stage1_rule)  # the same measurement and ranking
    sha = {s.name: s.sha for s in settings}
    assert sha["a2c"] == {s.name: s.sha for s in stage1}["a2c"]
    a2c = changes["a2c"]
    added = {name: {t: v for t, v in c.items() if a2c.get(t) != v} for name, c in changes.items()}
    assert added == {"a2c": {}, "a2c-mem": {"model": {"use_memory": True, "memory_size": 128}},
                     "a2c-bonus": {"env": {"count_bonus": 0.002}}, "a2c-bonus-hi": {"env": {"count_bonus": 0.01}},
                     "a2c-mem-bonus": {"model": {"use_memory": True, "memory_size": 128}, "env": {"count_bonus": 0.002}}}



def test_the_next_candidates_measure_as_the_diagnosis_and_change_one_thing_each():
    bench, settings, changes, rule = load_sweep("configs/sweeps/student-next.toml")
    diagnosis_bench, diagnosis, diagnosis_changes, diagnosis_rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)  # the same measurement and ranking
    a2c = diagnosis_changes["a2c"]
    added = {name: {t: v for t, v in c.items() if a2c.get(t) != v} for name, c in changes.items()}
    assert added == {"a2c-trajA": {"curriculum": {"name": "manual", "trajectory": "A", "pacing": 1_000_000}},
                     "a2c-wide": {"model": {"conv_channels": [32, 64, 128], "hidden": 128}}}

def test_a_sweep_file_with_a_table_of_another_name_is_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[sweep]\ntasks = ['M1S1:0.5']\n[settings.a]\n[rnak]\nkeys = ['M1S1:0.5 seconds']\n")
    with pytest.raises(ValueError, match="rnak: not known; known: base, rank, settings, sweep"):
        load_sweep(path)


def test_the_one_room_check_trains_the_a2c_defaults_and_the_preset_on_m1s1():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-oneroom.toml")
    _, stage1, _, _ = load_sweep("configs/sweeps/student.toml")
    tables = {s.name: s.tables for s in settings}
    assert tables["a2c"] == {s.name: s.tables for s in stage1}["a2c"]
    assert tables["recipe"] == tomllib.loads(Path("configs/student.toml").read_text())
    assert (bench.tasks, bench.max_frames, bench.stop_at, bench.episodes) == (("M1S1:0.5,0.8,0.9",), 3_000_000, 0.9, 200)
    assert [k.label for k in rule.keys][0].startswith("M1S1 90%")


def test_the_recipes_learning_rates_measure_as_the_one_room_check_and_change_only_the_rate():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-recipe-lr.toml")
    oneroom_bench, _, _, oneroom_rule = load_sweep("configs/sweeps/student-oneroom.toml")
    assert (bench, rule) == (oneroom_bench, oneroom_rule)
    preset = tomllib.loads(Path("configs/student.toml").read_text())
    for s, lr in zip(settings, (3e-4, 1e-3), strict=True):
        assert s.tables == preset | {"ppo": preset["ppo"] | {"lr": lr}}


def test_the_next2_candidates_measure_as_the_diagnosis_and_combine_what_came_before():
    bench, settings, changes, rule = load_sweep("configs/sweeps/student-next2.toml")
    diagnosis_bench, _, diagnosis_changes, diagnosis_rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)
    nxt = load_sweep("configs/sweeps/student-next.toml")[2]
    a2c = diagnosis_changes["a2c"]
    assert changes["a2c-trajA-wide"] == nxt["a2c-trajA"] | {"model": nxt["a2c-wide"]["model"]}
    assert changes["a2c-mem-T20"] == diagnosis_changes["a2c-mem"] | {"a2c": a2c["a2c"] | {"frames_per_env": 20}}


def test_the_preset_at_the_faster_rate_measures_on_m3s3_as_the_diagnosis():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-recipe-m3s3.toml")
    diagnosis_bench, _, _, diagnosis_rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)
    faster = next(s for s in load_sweep("configs/sweeps/student-recipe-lr.toml")[1] if s.name == "recipe-lr1e-3")
    tables = {s.name: s.tables for s in settings}
    assert tables["recipe-lr1e-3"] == faster.tables
    assert tables["recipe-lr1e-3-trajA"] == faster.tables | {"curriculum": {
        "name": "manual", "trajectory": "A", "pacing": 2_000_000, "advance_at": 0.9, "advance_window": 200}}


def test_the_layer_normed_preset_measures_on_m3s3_as_the_diagnosis():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-norm.toml")
    diagnosis_bench, _, _, diagnosis_rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)
    preset = next(s for s in load_sweep("configs/sweeps/student-recipe-m3s3.toml")[1] if s.name == "recipe-lr1e-3").tables
    tables = {s.name: s.tables for s in settings}
    normed = preset | {"model": preset["model"] | {"conv_norm": "layer"}}
    assert tables["recipe-layernorm-lr1e-3"] == normed
    assert tables["recipe-layernorm"] == normed | {"ppo": normed["ppo"] | {"lr": 1e-4}}


def test_the_memory_skip_settings_are_the_memory_runs_with_the_skip_measured_as_the_diagnosis():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-skip.toml")
    diagnosis_bench, diagnosis, _, diagnosis_rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)
    t20 = next(s for s in load_sweep("configs/sweeps/student-next2.toml")[1] if s.name == "a2c-mem-T20").tables
    mem = next(s for s in diagnosis if s.name == "a2c-mem").tables
    tables = {s.name: s.tables for s in settings}

    def skipped(t):
        return t | {"model": t["model"] | {"memory_skip": True}}

    assert tables == {"a2c-mem-skip": skipped(mem), "a2c-mem-skip-T20": skipped(t20)}


def _a2c_and_skip_t20():
    """The diagnosis' sweep file (bench, rule) and the tables of its a2c and of student-skip's a2c-mem-skip-T20."""
    diagnosis_bench, diagnosis, _, diagnosis_rule = load_sweep("configs/sweeps/student-diagnosis.toml")
    a2c = next(s for s in diagnosis if s.name == "a2c").tables
    skip_t20 = next(s for s in load_sweep("configs/sweeps/student-skip.toml")[1] if s.name == "a2c-mem-skip-T20").tables
    return diagnosis_bench, diagnosis_rule, a2c, skip_t20


def _with_env(tables: dict, **env) -> dict:
    """A setting's tables with an [env] table of `env` (a shaping of the rewards)."""
    return tables | {"env": env}


def test_the_penalty_settings_are_earlier_students_with_the_penalty_measured_as_the_diagnosis():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-penalty.toml")
    diagnosis_bench, diagnosis_rule, a2c, skip_t20 = _a2c_and_skip_t20()
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)
    assert {s.name: s.tables for s in settings} == {
        "a2c-pen-small": _with_env(a2c, wrong_end_penalty=0.1), "a2c-pen-half": _with_env(a2c, wrong_end_penalty=0.5),
        "a2c-mem-skip-T20-pen-small": _with_env(skip_t20, wrong_end_penalty=0.1)}


def test_the_entropy_settings_are_earlier_students_with_a_smaller_bonus_measured_as_the_diagnosis():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-entropy.toml")
    diagnosis_bench, diagnosis_rule, a2c, skip_t20 = _a2c_and_skip_t20()
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)

    def bonus(t, coef):
        return t | {"a2c": t["a2c"] | {"entropy_coef": coef}}

    assert {s.name: s.tables for s in settings} == {
        "a2c-ent-tenth": bonus(a2c, 0.001), "a2c-ent-zero": bonus(a2c, 0.0),
        "a2c-mem-skip-T20-ent-tenth": bonus(skip_t20, 0.001)}


def test_the_parts_of_the_target_task_train_earlier_students_alone_with_the_diagnosis_measurement():
    bench, settings, _, _ = load_sweep("configs/sweeps/student-parts.toml")
    diagnosis_bench, _, a2c, skip_t20 = _a2c_and_skip_t20()
    assert {s.name: s.tables for s in settings} == {"a2c": a2c, "a2c-mem-skip-T20": skip_t20}
    assert bench.tasks == ("M1S3:0.5,0.8,0.9", "M2S1:0.5,0.8,0.9") and bench.max_frames == 5_000_000
    assert (bench.eval_every, bench.episodes, bench.stop_at) == (
        diagnosis_bench.eval_every, diagnosis_bench.episodes, diagnosis_bench.stop_at)


def test_the_room_settings_are_earlier_students_with_the_bonus_measured_as_the_parts():
    bench, settings, _, _ = load_sweep("configs/sweeps/student-rooms.toml")
    parts_bench = load_sweep("configs/sweeps/student-parts.toml")[0]
    _, _, a2c, skip_t20 = _a2c_and_skip_t20()
    assert {s.name: s.tables for s in settings} == {
        "a2c-room-small": _with_env(a2c, room_bonus=0.1), "a2c-room": _with_env(a2c, room_bonus=0.3),
        "a2c-mem-skip-T20-room-small": _with_env(skip_t20, room_bonus=0.1)}
    assert bench.tasks == ("M1S3:0.5,0.8,0.9",)
    assert (bench.max_frames, bench.eval_every, bench.episodes, bench.stop_at) == (
        parts_bench.max_frames, parts_bench.eval_every, parts_bench.episodes, parts_bench.stop_at)


def test_the_room_setting_on_the_target_is_student_rooms_best_measured_as_the_diagnosis():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-rooms-m3s3.toml")
    diagnosis_bench, diagnosis_rule, _, _ = _a2c_and_skip_t20()
    rooms = {s.name: s.tables for s in load_sweep("configs/sweeps/student-rooms.toml")[1]}
    assert (bench, rule) == (diagnosis_bench, diagnosis_rule)
    assert {s.name: s.tables for s in settings} == {
        "a2c-mem-skip-T20-room-small": rooms["a2c-mem-skip-T20-room-small"]}


def test_stage_two_trains_the_room_student_on_two_seeds_to_50m_frames():
    bench, settings, _, _ = load_sweep("configs/sweeps/student-50m.toml")
    rooms_bench, rooms, _, _ = load_sweep("configs/sweeps/student-rooms-m3s3.toml")
    assert {s.name: s.tables for s in settings} == {s.name: s.tables for s in rooms}
    assert (bench.tasks, bench.seeds, bench.max_frames, bench.eval_every) == (rooms_bench.tasks, 2, 50_000_000, 500_000)
    assert (bench.episodes, bench.stop_at) == (rooms_bench.episodes, rooms_bench.stop_at)


def test_the_larger_room_bonus_for_the_memory_student_is_measured_as_student_rooms():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-rooms2.toml")
    rooms_bench, rooms, _, rooms_rule = load_sweep("configs/sweeps/student-rooms.toml")
    _, _, _, skip_t20 = _a2c_and_skip_t20()
    assert (bench, rule) == (rooms_bench, rooms_rule)
    assert {s.name: s.tables for s in settings} == {"a2c-mem-skip-T20-room": _with_env(skip_t20, room_bonus=0.3)}


def test_the_curricula_for_the_room_student_are_stage_twos_setting_with_a_teacher_measured_as_stage_two():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-curricula.toml")
    stage2_bench, stage2, _, stage2_rule = load_sweep("configs/sweeps/student-50m.toml")
    room = stage2[0].tables
    manual = {"name": "manual", "pacing": 2_000_000, "advance_at": 0.9, "advance_window": 200}
    assert {s.name: s.tables for s in settings} == {
        "room-trajC": room | {"curriculum": manual | {"trajectory": "C"}},
        "room-trajB": room | {"curriculum": manual | {"trajectory": "B"}},
        "room-sampling": room | {"curriculum": {"name": "sampling", "teacher_frames": 8_000_000}}}
    assert rule == stage2_rule
    assert (bench.tasks, bench.seeds, bench.max_frames) == (stage2_bench.tasks, 1, 20_000_000)
    assert (bench.eval_every, bench.episodes, bench.stop_at) == (
        stage2_bench.eval_every, stage2_bench.episodes, stage2_bench.stop_at)


def test_the_room_students_entropy_settings_change_only_the_bonus_measured_as_the_curricula():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-room-entropy.toml")
    curricula_bench, _, _, curricula_rule = load_sweep("configs/sweeps/student-curricula.toml")
    room = load_sweep("configs/sweeps/student-50m.toml")[1][0].tables
    assert (bench, rule) == (curricula_bench, curricula_rule)
    assert {s.name: s.tables for s in settings} == {
        "room-ent-decay": room | {"a2c": room["a2c"] | {"entropy_schedule": "linear", "entropy_coef_end": 0.001}},
        "room-ent-tenth": room | {"a2c": room["a2c"] | {"entropy_coef": 0.001}}}


def test_the_room_students_penalty_settings_add_only_the_penalty_measured_as_the_curricula():
    bench, settings, _, rule = load_sweep("configs/sweeps/student-room-penalty.toml")
    curricula_bench, _, _, curricula_rule = load_sweep("configs/sweeps/student-curricula.toml")
    room = load_sweep("configs/sweeps/student-50m.toml")[1][0].tables
    assert (bench, rule) == (curricula_bench, curricula_rule)
    assert {s.name: s.tables for s in settings} == {
        "room-pen-small": _with_env(room, room_bonus=0.1, wrong_end_penalty=0.1),
        "room-pen": _with_env(room, room_bonus=0.1, wrong_end_penalty=0.3)}
