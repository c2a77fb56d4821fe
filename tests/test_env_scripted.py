"""Scripted episodes: a planner walks to a chosen thing and picks it up or switches it on."""

from __future__ import annotations

from collections import deque

import pytest
from minigrid.core.world_object import Door

from common.env.household import Actions, HouseholdEnv

_DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def _path_to_neighbour(env, goal):
    """Shortest cell path from the agent to a free cell next to `goal` (doors passable)."""
    start = tuple(env.agent_pos)
    prev = {start: None}
    todo = deque([start])
    while todo:
        cell = todo.popleft()
        if abs(cell[0] - goal[0]) + abs(cell[1] - goal[1]) == 1:
            path = []
            while cell is not None:
                path.append(cell)
                cell = prev[cell]
            return path[::-1]
        for dx, dy in _DIRS:
            q = (cell[0] + dx, cell[1] + dy)
            obj = env.grid.get(*q)
            if q not in prev and (obj is None or isinstance(obj, Door)):
                prev[q] = cell
                todo.append(q)
    raise AssertionError(f"{goal} unreachable")


def _face(env, target):
    """Turn towards the adjacent cell `target`; returns the results of the turns."""
    want = _DIRS.index((target[0] - env.agent_pos[0], target[1] - env.agent_pos[1]))
    out = []
    while env.agent_dir != want:
        turn = Actions.turn_right if (want - env.agent_dir) % 4 == 1 else Actions.turn_left
        out.append(env.step(turn))
    return out


def walk_and_act(env, goal, action):
    """Walk next to `goal`, face it and do `action`; returns every step's result."""
    steps = []
    path = _path_to_neighbour(env, goal)
    for nxt in path[1:]:
        steps += _face(env, nxt)
        door = env.grid.get(*nxt)
        if isinstance(door, Door) and not door.is_open:
            steps.append(env.step(Actions.toggle))
        steps.append(env.step(Actions.move_forward))
        assert tuple(env.agent_pos) == nxt
    steps += _face(env, goal)
    steps.append(env.step(action))
    for _, _, terminated, truncated, _ in steps[:-1]:
        assert not (terminated or truncated)
    return steps


def _episode(subtask, kind, seeds=range(200)):
    env = HouseholdEnv(subtask=subtask, max_steps=2000)  # room for every walk
    for seed in seeds:
        _, info = env.reset(seed=seed)
        if info["mission_kind"] == kind:
            return env, info
    raise AssertionError(f"no {kind} mission in {subtask}")


@pytest.mark.parametrize("subtask,kind", [("M1S1", "fetch"), ("M2S2", "fetch"),
                                          ("M3S3", "fetch"), ("M3S3", "switch"),
                                          ("M3S1", "switch")])
def test_walking_to_the_target_succeeds(subtask, kind):
    env, info = _episode(subtask, kind)
    action = Actions.pickup if kind == "fetch" else Actions.toggle
    steps = walk_and_act(env, tuple(info["target"]["pos"]), action)
    _, reward, terminated, truncated, last = steps[-1]
    assert terminated and not truncated
    assert last == {"success": True, "outcome": "success"}
    assert reward == pytest.approx(1 - 0.9 * len(steps) / env.max_steps)
    assert env.step_count == len(steps)
    assert sum(r for _, r, *_ in steps[:-1]) == 0


@pytest.mark.parametrize("subtask", ["M3S1", "M3S3"])
def test_the_default_max_steps_leaves_room_for_a_shortest_walk(subtask):
    env = HouseholdEnv(subtask=subtask)
    for seed in range(100):
        _, info = env.reset(seed=seed)
        action = Actions.pickup if info["mission_kind"] == "fetch" else Actions.toggle
        steps = walk_and_act(env, tuple(info["target"]["pos"]), action)
        assert steps[-1][4]["outcome"] == "success"
        assert steps[-1][1] == pytest.approx(1 - 0.9 * len(steps) / info["max_steps"])


@pytest.mark.parametrize("kind", ["fetch", "switch"])
def test_wrong_pickup_fails(kind):
    env, info = _episode("M3S3", kind)
    wrong = next(o for o in info["objects"] if o["pos"] != info["target"]["pos"])
    _, reward, terminated, truncated, last = walk_and_act(env, tuple(wrong["pos"]), Actions.pickup)[-1]
    assert terminated and not truncated and reward == 0
    assert last == {"success": False, "outcome": "wrong_object"}


@pytest.mark.parametrize("kind", ["fetch", "switch"])
def test_wrong_switch_on_fails(kind):
    env, info = _episode("M3S3", kind)
    wrong = next(a for a in info["appliances"] if a["pos"] != info["target"]["pos"])
    _, reward, terminated, truncated, last = walk_and_act(env, tuple(wrong["pos"]), Actions.toggle)[-1]
    assert terminated and not truncated and reward == 0
    assert last == {"success": False, "outcome": "wrong_appliance"}
    assert env.grid.get(*wrong["pos"]).is_on


def test_toggle_switches_doors_and_furniture_blocks():
    env = HouseholdEnv(subtask="M3S2")
    _, info = env.reset(seed=0)
    door = info["doors"][0]
    walk_and_act(env, tuple(door["pos"]), Actions.turn_left)  # stand next to it, facing it
    env.step(Actions.turn_right)
    before = env.grid.get(*door["pos"]).is_open
    env.step(Actions.toggle)
    assert env.grid.get(*door["pos"]).is_open != before
    table = next(f for f in info["furniture"])
    walk_and_act(env, tuple(table["pos"]), Actions.move_forward)
    assert tuple(env.agent_pos) != tuple(table["pos"])
