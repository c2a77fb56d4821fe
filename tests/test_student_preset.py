"""The student preset (configs/student.toml) and the room student (configs/room-student.toml): the
same tables as the search's settings they come from, and a `tscl up` that trains with each."""

from __future__ import annotations

import json
import tomllib

import pytest

from lab.sweep.config import load_sweep
from tests.conftest import ROOT

PRESET = ROOT / "configs" / "student.toml"
SEARCH = ROOT / "configs" / "sweeps" / "student.toml"
ROOM_STUDENT = ROOT / "configs" / "room-student.toml"


def test_the_preset_is_the_searchs_recipe_setting():
    preset = tomllib.loads(PRESET.read_text())
    _, settings, _, rule = load_sweep(SEARCH)  # every setting is one tscl up accepts
    recipe = next(s for s in settings if s.name == "recipe")
    assert recipe.tables == preset and preset["learner"]["threads"] == 2
    assert [s.name for s in settings] == ["a2c", "recipe", "recipe-nomem", "recipe-nofilm"] and rule is not None


def test_the_room_student_is_stage_twos_setting():
    [setting] = load_sweep(ROOT / "configs" / "sweeps" / "student-50m.toml")[1]
    assert setting.tables == tomllib.loads(ROOM_STUDENT.read_text())


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_up_trains_with_the_room_student_and_its_bonus_reaches_the_run(procs, endpoint, tmp_path):
    run_dir = tmp_path / "room"
    up = procs.start("up", "--config", str(ROOM_STUDENT), "--subtask", "M3S3", "--frames", "1280", "--eval-every", "1280",
                     "--eval-episodes", "4", "--listen", endpoint, "--run-dir", str(run_dir), "--no-progress", name="up")
    assert up.wait(200) == 0, procs.log(up)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["learner"]["model"]["memory_skip"] and config["worker"]["env"]["room_bonus"] == 0.1, config
    rows = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
    assert rows[-1]["frames"] >= 1280 and "eval/M3S3/success_sampled" in rows[-1]


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_up_trains_with_the_preset(procs, endpoint, tmp_path):
    run_dir = tmp_path / "student"
    # One round of the preset's 2 workers x 32 envs x 40 frames, then its evaluation of both policies.
    up = procs.start("up", "--config", str(PRESET), "--subtask", "M3S3", "--frames", "2560", "--eval-every", "2560",
                     "--eval-episodes", "4", "--listen", endpoint, "--run-dir", str(run_dir), "--no-progress", name="up")
    assert up.wait(200) == 0, procs.log(up)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["learner"]["algo"] == "ppo" and config["learner"]["model"]["film_blocks"] == 2
    assert config["learner"]["ppo"]["chunk_memory"] == "worker" and config["learner"]["ppo"]["reward_scale"] == 20.0
    rows = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
    assert rows[-1]["frames"] >= 2560 and "eval/M3S3/success_sampled" in rows[-1]
