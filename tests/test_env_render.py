"""Pictures: every new object type, colour and on/off state is drawn distinguishably."""

from __future__ import annotations

import itertools

import numpy as np
from minigrid.core.grid import Grid

from common.env.encoding import APPLIANCE_TYPES, FURNITURE_TYPES, OBJECT_COLORS, OBJECT_TYPES
from common.env.household import HouseholdEnv
from common.env.things import Appliance, Furniture, HouseholdObject


def _things():
    for t in OBJECT_TYPES:
        for c in OBJECT_COLORS:
            yield f"{c} {t}", HouseholdObject(t, c)
    for t in FURNITURE_TYPES:
        if t in APPLIANCE_TYPES:
            off, on = Appliance(t), Appliance(t)
            on.is_on = True
            yield f"{t} off", off
            yield f"{t} on", on
        else:
            yield t, Furniture(t)


def test_every_thing_has_its_own_tile():
    tiles = {name: Grid.render_tile(obj, tile_size=32) for name, obj in _things()}
    empty = Grid.render_tile(None, tile_size=32)
    for name, tile in tiles.items():
        assert (np.abs(tile.astype(int) - empty).sum(axis=2) > 30).sum() > 20, f"{name} barely drawn"
    for (a, ta), (b, tb) in itertools.combinations(tiles.items(), 2):
        assert not np.array_equal(ta, tb), f"{a} and {b} look the same"


def test_render_shows_the_whole_map_and_switching_on():
    env = HouseholdEnv(subtask="M3S1", render_mode="rgb_array")
    _, info = env.reset(seed=1)
    before = env.render()
    assert before.shape == (env.height * env.tile_size, env.width * env.tile_size, 3)
    assert before.dtype == np.uint8
    light = next(a for a in info["appliances"] if a["type"] == "light")
    env.grid.get(*light["pos"]).is_on = True
    after = env.render()
    x, y = light["pos"]
    s = env.tile_size
    assert not np.array_equal(before[y * s:(y + 1) * s, x * s:(x + 1) * s], after[y * s:(y + 1) * s, x * s:(x + 1) * s])
