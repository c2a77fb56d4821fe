"""Outcome counts: episodes classified by facet from hand-built and real reset infos, and counted in evaluate."""

from __future__ import annotations

import numpy as np
import pytest

from common.rl import outcomes
from common.rl.outcomes import Record, count, flat, flat_names, outcome_of, record
from common.rl.rollout import EVAL_SEEDS
from tests.conftest import UniformPolicy


def _house(kind="fetch", agent=(2, 2), objects=(), appliances=(), target=None):
    """A reset info as HouseholdEnv describes an episode: a kitchen (0..6 x 0..6) and a bedroom right of it."""
    rooms = [{"type": "kitchen", "top_left": [0, 0], "width": 7, "height": 7},
             {"type": "bedroom", "top_left": [6, 0], "width": 7, "height": 7}]
    return {"mission_kind": kind, "target": target, "rooms": rooms, "objects": list(objects),
            "appliances": list(appliances), "agent": {"pos": list(agent), "dir": 0}}


RED_CUP_KITCHEN = {"type": "cup", "color": "red", "room": "kitchen", "pos": [3, 3]}
LIGHT_BEDROOM = {"type": "light", "room": "bedroom", "pos": [9, 2]}


def test_a_fetch_needs_its_room_word_only_where_a_twin_of_the_target_is_elsewhere():
    target = {**RED_CUP_KITCHEN}
    alone = _house(objects=[RED_CUP_KITCHEN, {"type": "cup", "color": "blue", "room": "bedroom", "pos": [8, 3]},
                            {"type": "pen", "color": "red", "room": "bedroom", "pos": [9, 4]}], target=target)
    twin = _house(objects=[RED_CUP_KITCHEN, {"type": "cup", "color": "red", "room": "bedroom", "pos": [8, 3]}],
                  target=target)
    assert record(alone, {"outcome": "success"}, 0.8, False) == Record(
        outcome="success", kind="fetch", target_room="same", room_word="not_needed", rooms="2")
    assert record(twin, {"outcome": "wrong_object"}, 0.0, False).room_word == "needed"


def test_a_switch_needs_its_room_word_where_its_appliance_type_is_in_another_room():
    target = {"type": "light", "color": None, "room": "kitchen", "pos": [1, 4]}
    kitchen_light = {"type": "light", "room": "kitchen", "pos": [1, 4]}
    tv = {"type": "tv", "room": "bedroom", "pos": [9, 5]}
    one_light = _house("switch", agent=(8, 3), appliances=[kitchen_light, tv], target=target)
    two_lights = _house("switch", agent=(8, 3), appliances=[kitchen_light, tv, LIGHT_BEDROOM], target=target)
    assert record(one_light, {"outcome": "wrong_appliance"}, 0.0, False) == Record(
        outcome="wrong_appliance", kind="switch", target_room="other", room_word="not_needed", rooms="2")
    assert record(two_lights, {"outcome": "timeout"}, 0.0, True).room_word == "needed"


def _three_rooms(agent, doors):
    """A kitchen (0..6 x 0..6), a bedroom right of it (6..12) and a bathroom below the bedroom (6..12 x 6..12),
    the doors in their shared walls; the target is a light in the bathroom."""
    rooms = [{"type": "kitchen", "top_left": [0, 0], "width": 7, "height": 7},
             {"type": "bedroom", "top_left": [6, 0], "width": 7, "height": 7},
             {"type": "bathroom", "top_left": [6, 6], "width": 7, "height": 7}]
    light = {"type": "light", "room": "bathroom", "pos": [9, 10]}
    return {"mission_kind": "switch", "target": {**light, "color": None}, "rooms": rooms, "objects": [],
            "appliances": [light], "agent": {"pos": list(agent), "dir": 0},
            "doors": [{"pos": [6, 3], "open": doors[0]}, {"pos": [9, 6], "open": doors[1]}]}


def test_the_doors_facet_reads_the_doors_on_the_way_to_the_targets_room():
    def doors(agent, state):
        return record(_three_rooms(agent, state), {"outcome": "timeout"}, 0.0, True).doors

    kitchen, bedroom, bathroom = (2, 2), (8, 2), (8, 9)
    assert doors(bathroom, (False, False)) == "none"  # the target's own room: no door on the way
    assert doors(bedroom, (False, True)) == "open"  # only the bedroom-bathroom door is on the way
    assert doors(bedroom, (True, False)) == "closed"
    assert doors(kitchen, (True, True)) == "open"
    assert doors(kitchen, (False, True)) == "closed" and doors(kitchen, (True, False)) == "closed"
    # A reset info without doors (an older description) has no doors facet; a door joining nothing is ignored.
    no_doors = {k: v for k, v in _three_rooms(kitchen, (True, True)).items() if k != "doors"}
    assert record(no_doors, {}, 0.0, True).doors is None
    cut_off = _three_rooms(kitchen, (True, True))
    cut_off["doors"] = [{"pos": [6, 3], "open": True}, {"pos": [1, 1], "open": False}]
    assert record(cut_off, {}, 0.0, True).doors is None  # no door joins the bedroom to the bathroom


def test_the_start_room_is_the_one_whose_inside_holds_the_agent():
    # x = 6 is the wall the two rooms share: x = 5 is the kitchen's last column, 7 the bedroom's first.
    assert record(_house(agent=(5, 1), objects=[RED_CUP_KITCHEN], target=RED_CUP_KITCHEN), {}, 0, True).target_room == "same"
    assert record(_house(agent=(7, 1), objects=[RED_CUP_KITCHEN], target=RED_CUP_KITCHEN), {}, 0, True).target_room == "other"


def test_an_environment_that_does_not_describe_itself_still_counts_without_facets():
    # A BabyAI level: no outcome in the info, a positive reward on success, 0 on a failure (wrong pickup).
    assert outcome_of({}, 0.7, False) == "success" and outcome_of({}, 0.0, False) == "failure"
    assert outcome_of({}, 0.0, True) == "timeout"
    assert outcome_of({"success": False}, 0.5, False) == "failure"  # an env's own success flag wins over the reward
    assert outcome_of({"outcome": "exploded"}, 0.0, True) == "timeout"  # not a household outcome: read as any env's
    for reset_info in ({}, None, {"mission": "go to the red ball"}, {**_house(), "mission_kind": "goto"}):
        assert record(reset_info, {}, 0.9, False) == Record(outcome="success")
    counts = count([Record(outcome="success"), Record(outcome="failure"), Record(outcome="timeout")])
    assert counts == {"episodes": 3, "all": {"success": 1, "wrong_object": 0, "wrong_appliance": 0, "timeout": 1,
                                              "failure": 1}}
    assert flat(counts) == {f"all/{o}": n for o, n in counts["all"].items()}


def test_counts_by_facet():
    records = [Record(outcome="success", kind="fetch", target_room="same", room_word="not_needed", rooms="1", doors="none"),
               Record(outcome="wrong_object", kind="fetch", target_room="other", room_word="needed", rooms="3", doors="open"),
               Record(outcome="wrong_appliance", kind="switch", target_room="other", room_word="needed", rooms="3",
                      doors="closed"),
               Record(outcome="wrong_appliance", kind="switch", target_room="other", room_word="needed", rooms="4",
                      doors="closed")]
    counts = count(records)
    assert counts["episodes"] == 4 and counts["all"]["wrong_appliance"] == 2 and counts["all"]["failure"] == 0
    assert counts["kind"]["switch"] == {"success": 0, "wrong_object": 0, "wrong_appliance": 2, "timeout": 0}
    assert counts["kind"]["fetch"]["success"] == 1 and counts["kind"]["fetch"]["wrong_object"] == 1
    assert counts["target_room"]["other"]["wrong_appliance"] == 2 and counts["target_room"]["same"]["success"] == 1
    assert counts["room_word"]["needed"] == {"success": 0, "wrong_object": 1, "wrong_appliance": 2, "timeout": 0}
    assert counts["rooms"]["3"]["wrong_object"] == 1 and counts["rooms"]["2"] == dict.fromkeys(outcomes.HOUSEHOLD_OUTCOMES, 0)
    assert counts["doors"]["closed"]["wrong_appliance"] == 2 and counts["doors"]["none"]["success"] == 1
    # Flat: every fixed name, none other, and the same numbers.
    flat_counts = flat(counts)
    assert list(flat_counts) == list(flat_names())
    assert flat_counts["rooms/4/wrong_appliance"] == 1 and flat_counts["kind/switch/wrong_appliance"] == 2
    assert count([]) == {"episodes": 0, "all": dict.fromkeys(outcomes.OUTCOMES, 0)}


def _truth(env) -> Record:
    """An episode's facets read from the environment's own objects, not from its reset info."""
    from common.env.things import Appliance, HouseholdObject

    start = next(r.type for r in env.rooms if r.contains(*env.agent_pos))
    target_room = next(r.type for r in env.rooms if r.contains(*env.target.cur_pos))
    kind = HouseholdObject if env.mission_kind == "fetch" else Appliance
    twins = [c for c in env.grid.grid if isinstance(c, kind) and c is not env.target and c.type == env.target.type
             and (kind is Appliance or c.color == env.target.color)]
    return Record(outcome="success", kind=env.mission_kind, target_room="same" if start == target_room else "other",
                  room_word="needed" if twins else "not_needed", rooms=str(len(env.rooms)),
                  doors=_doors_by_flood(env, start == target_room))


def _doors_by_flood(env, same_room: bool) -> str:
    """none, open or closed, from the grid: can the agent's cell reach the target's without crossing a closed
    door (walls stop the fill; everything else lets it through, the question being the rooms, not the path)?"""
    from minigrid.core.world_object import Door, Wall

    if same_room:
        return "none"
    seen, frontier = {tuple(env.agent_pos)}, [tuple(env.agent_pos)]
    while frontier:
        x, y = frontier.pop()
        for nxt in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            cell = env.grid.get(*nxt)
            if nxt in seen or isinstance(cell, Wall) or (isinstance(cell, Door) and not cell.is_open):
                continue
            seen.add(nxt)
            frontier.append(nxt)
    return "open" if tuple(env.target.cur_pos) in seen else "closed"


def test_real_episodes_are_classified_as_their_houses_are():
    from common.env.household import HouseholdEnv
    from common.env.missions import names_room

    env = HouseholdEnv(subtask="M3S3")
    records = []
    for seed in range(EVAL_SEEDS[0], EVAL_SEEDS[0] + 300):
        _, info = env.reset(seed=seed)
        r = record(info, {"outcome": "success"}, 1.0, False)
        assert r == _truth(env), seed
        if r.kind == "fetch" and r.room_word == "needed":
            assert names_room(info["template"]), seed  # the ambiguity rule: a twin only where the room is named
        records.append(r)
    counts = count(records)
    kinds = {k: sum(v.values()) for k, v in counts["kind"].items()}
    # What a planner outside the project measured on M3S3 (issue 39): the target starts outside the agent's
    # room in 60% of episodes, and the room word alone picks it in about 28%; 75% of missions are fetches.
    assert 0.5 < sum(counts["target_room"]["other"].values()) / 300 < 0.7
    assert 0.18 < sum(counts["room_word"]["needed"].values()) / 300 < 0.38
    assert 0.65 < kinds["fetch"] / 300 < 0.85 and {r.rooms for r in records} == {"2", "3", "4"}
    # ... and 36% of its plans open a closed door (a tree of rooms: only a closed door on the way makes it open one).
    assert 0.26 < sum(counts["doors"]["closed"].values()) / 300 < 0.46


@pytest.mark.parametrize("subtask", ["M3S3", "M1S1"])
def test_evaluate_counts_every_episode_by_how_it_ended(subtask):
    from common.env.household import HouseholdEnv
    from common.rl.evaluation import evaluate

    ends = []
    r = evaluate(UniformPolicy(np.random.default_rng(0)), subtask, 40, batch=16, watch=lambda e, env, a, info, end: end and ends.append((e, info, end)))
    counts = r["outcomes"]
    assert counts["episodes"] == 40 and sum(counts["all"].values()) == 40 and counts["all"]["failure"] == 0
    assert counts["all"]["success"] == round(r["success_rate"] * 40)
    # Each episode's record is what its last step said, and every facet splits the same episodes.
    assert sorted(e for e, _, _ in ends) == list(range(40))
    assert all(end.outcome == info["outcome"] for _, info, end in ends)
    for name in outcomes.FACETS:
        by_outcome = {o: sum(counts[name][v][o] for v in counts[name]) for o in outcomes.HOUSEHOLD_OUTCOMES}
        assert by_outcome == {o: counts["all"][o] for o in outcomes.HOUSEHOLD_OUTCOMES}, name
    # The facets are those of the houses behind the seeds, read from the environments themselves.
    env = HouseholdEnv(subtask=subtask)
    truths = []
    for seed in range(EVAL_SEEDS[0], EVAL_SEEDS[0] + 40):
        env.reset(seed=seed)
        truths.append(_truth(env))
    for name, values in outcomes.FACETS.items():
        assert {v: sum(counts[name][v].values()) for v in values} == {
            v: sum(t.facet(name) == v for t in truths) for v in values}, name


def test_a_babyai_level_counts_its_real_episodes_without_facets():
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the BabyAI levels)

    env = gym.make("BabyAI-GoToRedBallGrey-v0")
    rng = np.random.default_rng(0)
    records, ends = [], []
    for seed in range(20):
        _, reset_info = env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            _, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        records.append(record(reset_info, info, reward, truncated))
        ends.append((reward > 0, truncated))
    assert [r.outcome for r in records] == ["success" if won else "timeout" if out else "failure" for won, out in ends]
    assert {r.outcome for r in records} >= {"success", "timeout"}  # random actions on a small level: both happen
    assert all(r == Record(outcome=r.outcome) for r in records)
    counts = count(records)
    assert set(counts) == {"episodes", "all"} and sum(counts["all"].values()) == 20
