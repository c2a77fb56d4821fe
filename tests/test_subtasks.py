"""The subtask grid: the default grid (paper fig. 3), and loading other grids from TOML."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from common.env.household import HouseholdEnv
from common.env.missions import TEMPLATES
from common.env.subtasks import DEFAULT_GRID, DEFAULT_GRID_PATH, GridError, load_grid, parse_grid


def test_default_grid_is_spec_section_3():
    g = DEFAULT_GRID
    assert g.ids == ("M1S1", "M1S2", "M1S3", "M2S1", "M2S2", "M2S3", "M3S1", "M3S2", "M3S3")
    assert g.target == "M3S3"
    assert g.trajectories == {
        "A": ("M1S1", "M2S1", "M3S1", "M3S2", "M3S3"),
        "B": ("M1S1", "M2S1", "M2S2", "M3S2", "M3S3"),
        "C": ("M1S1", "M1S2", "M1S3", "M2S3", "M3S3"),
    }
    m1, m2, m3 = (g.get(f"M{i}S1").mission for i in (1, 2, 3))
    assert m1.fetch_prob == 1 and len(m1.object_types) == 2 and len(m1.colors) == 2 and len(m1.templates) == 1
    assert m2.fetch_prob == 1 and len(m2.object_types) == 5 and len(m2.colors) == 5
    assert set(m2.templates) == {t for t in TEMPLATES if t.startswith("fetch")}
    assert m3.fetch_prob == 0.75 and set(m3.templates) == set(TEMPLATES) and len(TEMPLATES) == 10
    rooms = [(g.get(f"M1S{i}").spatial.min_rooms, g.get(f"M1S{i}").spatial.max_rooms) for i in (1, 2, 3)]
    assert rooms == [(1, 1), (2, 2), (2, 4)]
    assert all((g.get(s).spatial.min_size, g.get(s).spatial.max_size) == (6, 9) for s in g.ids)


def test_frozen_and_unknown_id():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_GRID.target = "M1S1"
    with pytest.raises(ValueError, match="allowed: M1S1, .*M3S3"):
        DEFAULT_GRID.get("M4S1")


def test_load_grid_round_trips_the_default_file():
    assert load_grid(DEFAULT_GRID_PATH) == DEFAULT_GRID


def _default_data():
    with open(DEFAULT_GRID_PATH, "rb") as f:
        return tomllib.load(f)


def test_a_user_defined_grid(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('''
target = "M2S2"
[mission.M1]
fetch_prob = 0.5
object_types = ["pen"]
colors = ["red", "green"]
templates = ["fetch4", "switch2"]
[mission.M2]
fetch_prob = 0.0
object_types = ["cup", "bowl"]
colors = ["blue"]
templates = ["switch1"]
[spatial.S1]
rooms = [3, 3]
room_size = [7, 7]
[spatial.S2]
rooms = [4, 4]
[trajectories]
short = ["M1S1", "M2S2"]
''')
    grid = load_grid(path)
    assert grid.ids == ("M1S1", "M1S2", "M2S1", "M2S2") and grid.trajectories == {"short": ("M1S1", "M2S2")}
    env = HouseholdEnv(subtask="M1S1", grid=grid)
    for seed in range(30):
        _, info = env.reset(seed=seed)
        assert len(info["rooms"]) == 3 and all(r["width"] == r["height"] == 7 for r in info["rooms"])
        assert info["template"] in ("fetch4", "switch2")
    _, info = env.reset(seed=0, options={"subtask": "M2S2"})
    assert info["mission_kind"] == "switch" and len(info["rooms"]) == 4


@pytest.mark.parametrize("edit,field", [
    (lambda d: d.pop("target"), "target"),
    (lambda d: d.update(target="M9S9"), "target"),
    (lambda d: d["mission"]["M1"].update(colors=["orange"]), "mission.M1.colors"),
    (lambda d: d["mission"]["M1"].update(object_types=[]), "mission.M1.object_types"),
    (lambda d: d["mission"]["M2"].update(fetch_prob=1.5), "mission.M2.fetch_prob"),
    (lambda d: d["mission"]["M3"].update(templates=["fetch1"]), "mission.M3.templates"),
    (lambda d: d["mission"]["M1"].update(templates=["fetch9"]), "mission.M1.templates"),
    (lambda d: d["mission"]["M1"].update(fetch_prb=1.0), "mission.M1.fetch_prb"),
    (lambda d: d["mission"]["M1"].update(object_types=["cup"], colors=["red"]), "mission.M1"),
    (lambda d: d["spatial"]["S3"].update(rooms=[2, 5]), "spatial.S3.rooms"),
    (lambda d: d["spatial"]["S3"].update(room_size=[4, 9]), "spatial.S3.room_size"),
    (lambda d: d["spatial"].update(X1={"rooms": [1, 1]}), "spatial.X1"),
    (lambda d: d["trajectories"].update(A=["M1S1", "M4S4"]), "trajectories.A"),
    (lambda d: d.update(extra=1), "extra"),
])
def test_bad_grids_name_the_field(edit, field):
    data = _default_data()
    edit(data)
    with pytest.raises(GridError) as e:
        parse_grid(data)
    assert str(e.value).startswith(field + ":") or str(e.value).startswith(field + "."), str(e.value)


def test_load_grid_reports_bad_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("target = ")
    with pytest.raises(GridError, match="not valid TOML"):
        load_grid(path)
