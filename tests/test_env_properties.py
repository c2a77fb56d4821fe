"""Properties of generated episodes over 500 seeds per spatial level (the environment of paper section 2.1).

Each check reads the episode back from the env's grid and its reset info, independently of
how the generator built it."""

from __future__ import annotations

import json
from collections import Counter, deque

import pytest
from minigrid.core.world_object import Door

from common.env.encoding import ROOM_FURNITURE, ROOM_TYPES
from common.env.household import HouseholdEnv
from common.env.missions import ROOM_WORDS, TEMPLATES
from common.env.subtasks import DEFAULT_GRID
from common.env.things import HouseholdObject

SEEDS = range(500)
M3_LEVELS = ["M3S1", "M3S2", "M3S3"]


def _episodes(subtask):
    env = HouseholdEnv(subtask=subtask)
    for seed in SEEDS:
        obs, info = env.reset(seed=seed)
        yield env, obs, info


@pytest.fixture(scope="module")
def episodes():
    """(env snapshot fields, obs, info) for every M3 spatial level; generated once."""
    out = {}
    for subtask in M3_LEVELS:
        out[subtask] = [(_snapshot(env), obs, info) for env, obs, info in _episodes(subtask)]
    return out


def _snapshot(env):
    return {"grid": list(env.grid.grid), "width": env.width, "height": env.height,
            "agent": tuple(env.agent_pos)}


def _reached(snap):
    """Cells reachable from the agent: floor and doors (closed ones open with toggle)."""
    w, cells = snap["width"], snap["grid"]
    seen = {snap["agent"]}
    todo = deque(seen)
    while todo:
        i, j = todo.popleft()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (i + di, j + dj)
            if 0 <= q[0] < w and 0 <= q[1] < snap["height"] and q not in seen:
                cell = cells[q[1] * w + q[0]]
                if cell is None or isinstance(cell, Door):
                    seen.add(q)
                    todo.append(q)
    return seen


def _can_touch(reached, pos):
    i, j = pos
    return any((i + di, j + dj) in reached for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)))


@pytest.mark.parametrize("subtask", M3_LEVELS)
def test_rooms_in_range_and_distinct(episodes, subtask):
    level = DEFAULT_GRID.get(subtask).spatial
    counts = Counter()
    for snap, _, info in episodes[subtask]:
        rooms = info["rooms"]
        counts[len(rooms)] += 1
        assert level.min_rooms <= len(rooms) <= level.max_rooms
        assert len({r["type"] for r in rooms}) == len(rooms)
        assert {r["type"] for r in rooms} <= set(ROOM_TYPES)
        for r in rooms:
            assert 6 <= r["width"] <= 9 and 6 <= r["height"] <= 9
        for k, a in enumerate(rooms):  # interiors never overlap
            for b in rooms[k + 1:]:
                ox = min(a["top_left"][0] + a["width"] - 1, b["top_left"][0] + b["width"] - 1) \
                    - max(a["top_left"][0] + 1, b["top_left"][0] + 1)
                oy = min(a["top_left"][1] + a["height"] - 1, b["top_left"][1] + b["height"] - 1) \
                    - max(a["top_left"][1] + 1, b["top_left"][1] + 1)
                assert ox <= 0 or oy <= 0
    assert set(counts) == set(range(level.min_rooms, level.max_rooms + 1))


@pytest.mark.parametrize("subtask", M3_LEVELS)
def test_furniture_exactly_the_rooms_table_row(episodes, subtask):
    for snap, _, info in episodes[subtask]:
        for room in info["rooms"]:
            items = [f["type"] for f in info["furniture"] + info["appliances"]
                     if f["room"] == room["type"]]
            assert sorted(items) == sorted(ROOM_FURNITURE[room["type"]])
        for f in info["furniture"] + info["appliances"]:
            cell = snap["grid"][f["pos"][1] * snap["width"] + f["pos"][0]]
            assert cell.type == f["type"] and not cell.can_overlap()
            if f in info["appliances"]:
                assert cell.is_on is False


@pytest.mark.parametrize("subtask", M3_LEVELS)
def test_objects_count_kinds_and_everything_reachable(episodes, subtask):
    level = DEFAULT_GRID.get(subtask).mission
    for snap, _, info in episodes[subtask]:
        assert len(info["objects"]) == len(info["rooms"]) + 1
        on_grid = [c for c in snap["grid"] if isinstance(c, HouseholdObject)]
        assert len(on_grid) == len(info["objects"])
        reached = _reached(snap)
        for o in info["objects"]:
            assert o["type"] in level.object_types and o["color"] in level.colors
            assert _can_touch(reached, o["pos"])
        for a in info["appliances"]:
            assert _can_touch(reached, a["pos"])
        assert _can_touch(reached, info["target"]["pos"])
        for d in info["doors"]:  # every room reachable: both sides of every door
            assert tuple(d["pos"]) in reached
            assert not snap["grid"][d["pos"][1] * snap["width"] + d["pos"][0]].is_locked
        start = snap["grid"][snap["agent"][1] * snap["width"] + snap["agent"][0]]
        assert start is None


def test_m1_objects_from_two_types_and_two_colours():
    level = DEFAULT_GRID.get("M1S3").mission
    assert len(level.object_types) == 2 and len(level.colors) == 2
    for _, _, info in _episodes("M1S3"):
        assert info["mission_kind"] == "fetch" and info["template"] == "fetch1"
        assert {(o["type"], o["color"]) for o in info["objects"]} <= {
            (t, c) for t in level.object_types for c in level.colors}


def test_fetch_share_in_m3(episodes):
    kinds = Counter(info["mission_kind"] for s in M3_LEVELS for _, _, info in episodes[s])
    share = kinds["fetch"] / sum(kinds.values())
    assert abs(share - 0.75) <= 0.04, kinds


def test_every_template_used(episodes):
    used = Counter(info["template"] for s in M3_LEVELS for _, _, info in episodes[s])
    assert set(used) == set(TEMPLATES)
    m2 = Counter(info["template"] for _, _, info in _episodes("M2S2"))
    assert set(m2) == {t for t in TEMPLATES if t.startswith("fetch")}


def _mentioned_room(text):
    rooms = [r for r, words in ROOM_WORDS.items() if f" {words}" in f" {text}"]
    assert len(rooms) <= 1
    return rooms[0] if rooms else None


@pytest.mark.parametrize("subtask", M3_LEVELS + ["M1S3"])
def test_mission_never_ambiguous(episodes, subtask):
    eps = episodes.get(subtask) or [(None, o, i) for _, o, i in _episodes(subtask)]
    for _, obs, info in eps:
        text = obs["mission"]
        words = text.split()
        room = _mentioned_room(text)
        target = info["target"]
        if info["mission_kind"] == "fetch":
            matches = [o for o in info["objects"]
                       if o["type"] in words and o["color"] in words
                       and (room is None or o["room"] == room)]
        else:
            assert room is not None
            matches = [a for a in info["appliances"] if a["type"] in words and a["room"] == room]
        assert len(matches) == 1, (text, info)
        assert matches[0]["pos"] == target["pos"] and matches[0]["room"] == target["room"]


def test_info_is_plain_json(episodes):
    for _, _, info in episodes["M3S3"][:50]:
        assert json.loads(json.dumps(info)) == info
        assert set(info) >= {"subtask", "mission_kind", "target", "rooms", "objects", "appliances"}
