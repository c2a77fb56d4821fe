"""[env] count_bonus, wrong_end_penalty and room_bonus: shaping of the learner's rewards, never of returns or successes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from gymnasium.envs.registration import register, registry

from common.env.factory import SHAPINGS, EnvConfig, check_contract, check_same, make_env, record
from common.rl.model import ModelConfig
from common.rl.rollout import EnvSlots
from tests.test_env_factory import _Odd

pytestmark = pytest.mark.timeout(60)


def test_each_step_gets_the_bonus_of_its_cells_visits_and_the_reward_is_the_envs():
    coef = 0.1
    plain, bonused = make_env(EnvConfig(), "M2S2"), make_env(EnvConfig(count_bonus=coef), "M2S2")
    plain.reset(seed=7)
    bonused.reset(seed=7)
    visits = {tuple(int(v) for v in bonused.unwrapped.agent_pos): 1}
    rng = np.random.default_rng(0)
    bonuses = set()
    for _ in range(300):
        action = int(rng.integers(5))
        a, b = plain.step(action), bonused.step(action)
        assert a[1:4] == b[1:4]  # reward, terminated, truncated: the env's own
        assert "bonus" not in a[4]
        cell = tuple(int(v) for v in bonused.unwrapped.agent_pos)
        visits[cell] = visits.get(cell, 0) + 1
        assert b[4]["bonus"] == pytest.approx(coef / math.sqrt(visits[cell]))
        bonuses.add(round(b[4]["bonus"], 6))
        if b[2] or b[3]:
            plain.reset(seed=8)
            bonused.reset(seed=8)
            visits = {tuple(int(v) for v in bonused.unwrapped.agent_pos): 1}  # counted per episode
    assert coef in bonuses and round(coef / math.sqrt(2), 6) in bonuses  # new cells and revisits both seen


def _slots_run(subtask: str, cfg: EnvConfig, steps: int) -> tuple[np.ndarray, list]:
    """The rewards [steps, 4] and the finished episodes of 4 env slots under the same random actions."""
    slots = EnvSlots(4, subtask, seed=3, make_env=lambda s: make_env(cfg, s))
    rng = np.random.default_rng(1)
    rewards, ended = [], []
    for _ in range(steps):
        r, _, e = slots.step(rng.integers(5, size=4))
        rewards.append(r)
        ended += e
    return np.array(rewards), ended


def test_env_slots_train_on_the_bonus_and_report_the_envs_returns():
    plain, plain_ends = _slots_run("M1S1", EnvConfig(), 200)
    bonused, bonused_ends = _slots_run("M1S1", EnvConfig(count_bonus=0.05), 200)
    assert plain_ends and [(e.ret, e.success, e.length) for e in plain_ends] == \
        [(e.ret, e.success, e.length) for e in bonused_ends]
    extra = bonused - plain
    assert extra.min() > 0 and extra.max() == pytest.approx(0.05)


@pytest.mark.parametrize("name", SHAPINGS)
def test_the_record_names_each_shaping_and_other_processes_refuse_another(name):
    # Absent when 0, as in runs from before it: their records still match.
    assert name not in record(EnvConfig(**{n: 0.01 for n in SHAPINGS if n != name}))
    ours = record(EnvConfig(**{name: 0.1}))
    assert ours[name] == "0.1"
    check_same(ours, record(EnvConfig(**{name: 0.1})), "same")
    for other in (EnvConfig(), EnvConfig(**{name: 0.2})):
        with pytest.raises(ValueError, match=f"^env.{name}: the learner's weights are for another environment"):
            check_same(ours, record(other), "the learner's weights")
    for bad in (-0.1, float("nan"), float("inf"), True, "0.1"):
        with pytest.raises(ValueError, match=f"env.{name} must be a finite number >= 0"):
            EnvConfig(**{name: bad})


def _ends(env, steps, seed):
    """Random steps through `env` (reset after each end): (reward, terminated, truncated, outcome, bonus) of each."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    out = []
    for i in range(steps):
        _, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        out.append((reward, terminated, truncated, info.get("outcome"), info.get("bonus")))
        if terminated or truncated:
            env.reset(seed=seed + 1 + i)
    return out


def test_a_wrong_end_costs_the_penalty_and_nothing_else_does():
    kwargs = {"max_steps": 30}  # timeouts too, in a few hundred steps
    plain = _ends(make_env(EnvConfig(kwargs=kwargs), "M3S3"), 3000, seed=5)
    shaped = _ends(make_env(EnvConfig(kwargs=kwargs, wrong_end_penalty=0.25), "M3S3"), 3000, seed=5)
    assert [s[:4] for s in shaped] == [p[:4] for p in plain]  # the env's rewards, ends and outcomes
    by_outcome = {}
    for _, _, _, outcome, bonus in shaped:
        by_outcome.setdefault(outcome, set()).add(bonus)
    assert by_outcome["wrong_object"] == {-0.25} and by_outcome["wrong_appliance"] == {-0.25}
    assert by_outcome["success"] == by_outcome["timeout"] == by_outcome[None] == {None}
    # With the count bonus too, the two terms add on a wrong end's step.
    both = _ends(make_env(EnvConfig(kwargs=kwargs, count_bonus=0.1, wrong_end_penalty=0.25), "M3S3"), 3000, seed=5)
    counted = _ends(make_env(EnvConfig(kwargs=kwargs, count_bonus=0.1), "M3S3"), 3000, seed=5)
    for (_, _, _, outcome, b), (_, _, _, _, c) in zip(both, counted):
        assert b == pytest.approx(c - (0.25 if outcome in ("wrong_object", "wrong_appliance") else 0.0))


def test_another_environments_failure_is_a_wrong_end(tmp_path):
    # An environment that ends every episode at once without a reward: the factory names that a failure.
    grid = _odd_grid(tmp_path)
    for _, terminated, _, outcome, bonus in _ends(make_env(EnvConfig(grid_file=str(grid), wrong_end_penalty=0.5),
                                                           _ODD_ID), 5, seed=0):
        assert terminated and outcome == "failure" and bonus == -0.5


def test_env_slots_train_on_the_penalty_and_report_the_envs_returns():
    plain, plain_ends = _slots_run("M2S2", EnvConfig(), 400)
    shaped, shaped_ends = _slots_run("M2S2", EnvConfig(wrong_end_penalty=0.3), 400)
    assert [(e.ret, e.success, e.length) for e in plain_ends] == [(e.ret, e.success, e.length) for e in shaped_ends]
    extra = shaped - plain
    wrong = sum(e.outcome in ("wrong_object", "wrong_appliance") for e in shaped_ends)
    assert np.all(np.isclose(extra, 0.0) | np.isclose(extra, -0.3)) and (extra < 0).sum() >= 1
    assert (extra < 0).sum() == wrong  # each wrong end is charged once, and nothing else


def _room_truth(info: dict, pos) -> int | None:
    """Which room of the reset info's list holds the cell (inside its walls), None for a door."""
    i, j = pos
    for k, r in enumerate(info["rooms"]):
        (x, y), w, h = r["top_left"], r["width"], r["height"]
        if x < i < x + w - 1 and y < j < y + h - 1:
            return k
    return None


def test_the_first_entry_of_each_other_room_gets_the_bonus_and_nothing_else_does():
    coef, kwargs = 0.3, {"max_steps": 400}
    plain, shaped = make_env(EnvConfig(kwargs=kwargs), "M1S3"), make_env(EnvConfig(kwargs=kwargs, room_bonus=coef), "M1S3")
    rng = np.random.default_rng(0)
    entries = 0
    for episode in range(30):
        plain.reset(seed=episode)
        _, info = shaped.reset(seed=episode)
        entered = {_room_truth(info, shaped.unwrapped.agent_pos)}
        bonuses = 0
        while True:
            action = int(rng.choice(4, p=[0.2, 0.2, 0.5, 0.1]))  # turns, forward, toggle: through doors, no pickups
            a, b = plain.step(action), shaped.step(action)
            assert a[1:4] == b[1:4] and "bonus" not in a[4]  # the env's rewards and ends
            room = _room_truth(info, shaped.unwrapped.agent_pos)
            new = room is not None and room not in entered
            entered.add(room)
            assert b[4].get("bonus") == (coef if new else None)
            bonuses += new
            if b[2] or b[3]:
                break
        assert bonuses <= len(info["rooms"]) - 1
        entries += bonuses
    assert entries >= 5  # doors are gone through, and paid


def test_a_roomgrid_levels_rooms_are_its_grid_of_rooms():
    import gymnasium

    from common.env.bonus import RoomBonus
    from common.env.factory import _silent
    from minigrid.envs.babyai.core import roomgrid_level

    roomgrid_level.print = _silent
    env = RoomBonus(gymnasium.make("BabyAI-GoTo-v0", disable_env_checker=True), 0.2)  # 3 x 3 rooms of 8 cells
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    step = env.unwrapped.room_size - 1  # neighbouring rooms share a wall
    entered, entries = {tuple(int(v) // step for v in env.unwrapped.agent_pos)}, 0
    for _ in range(3000):
        _, _, terminated, truncated, info = env.step(int(rng.choice([0, 1, 2, 5], p=[0.2, 0.2, 0.5, 0.1])))
        room = tuple(int(v) // step for v in env.unwrapped.agent_pos)
        assert info.get("bonus") == (0.2 if room not in entered else None)
        entered.add(room)
        entries += "bonus" in info
        if terminated or truncated:
            env.reset()
            entered = {tuple(int(v) // step for v in env.unwrapped.agent_pos)}
    assert entries >= 3


def test_env_slots_train_on_the_room_bonus_and_report_the_envs_returns():
    plain, plain_ends = _slots_run("M1S3", EnvConfig(), 1000)
    shaped, shaped_ends = _slots_run("M1S3", EnvConfig(room_bonus=0.2), 1000)
    assert [(e.ret, e.success, e.length) for e in plain_ends] == [(e.ret, e.success, e.length) for e in shaped_ends]
    extra = shaped - plain
    assert np.all(np.isclose(extra, 0.0) | np.isclose(extra, 0.2)) and (extra > 0).sum() >= 1


_ODD_ID = "TsclTestNoAgentPos-v0"


def _odd_grid(tmp_path) -> Path:
    """A grid whose one subtask is _Odd.Base: no agent_pos, every step ends the episode with reward 0."""
    if _ODD_ID not in registry:
        register(id=_ODD_ID, entry_point=_Odd.Base)
    grid = tmp_path / "odd.toml"
    grid.write_text(f'subtasks = ["{_ODD_ID}"]\ntarget = "{_ODD_ID}"\n\n[trajectories]\nA = ["{_ODD_ID}"]\n')
    return grid


def test_an_env_without_an_agent_position_or_rooms_cannot_take_the_bonuses(tmp_path):
    env_id, grid = _ODD_ID, _odd_grid(tmp_path)
    check_contract(EnvConfig(grid_file=str(grid)), ModelConfig(n_actions=7))
    with pytest.raises(ValueError, match=f"env: {env_id} has no agent_pos .* env.count_bonus needs one"):
        check_contract(EnvConfig(grid_file=str(grid), count_bonus=0.01), ModelConfig(n_actions=7))
    with pytest.raises(ValueError, match=f"env: {env_id} has no rooms .* env.room_bonus needs them"):
        check_contract(EnvConfig(grid_file=str(grid), room_bonus=0.1), ModelConfig(n_actions=7))
    babyai = str(Path(__file__).parents[1] / "common/env/grids/babyai.toml")
    check_contract(EnvConfig(grid_file=babyai, count_bonus=0.01, room_bonus=0.1), ModelConfig(n_actions=7))


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_tscl_up_trains_on_the_shaping_while_episodes_report_the_envs_returns(procs, endpoint, tmp_path):
    import json
    import threading

    from common.runtime import run_folder
    from common.runtime.checkpoint import load_torch
    from common.wire import messages, topics
    from tests.conftest import connect_to_up

    config = tmp_path / "bonus.toml"
    config.write_text("[env]\ncount_bonus = 0.05\nwrong_end_penalty = 0.2\nroom_bonus = 0.1\n")  # one room: no entries
    run_dir = tmp_path / "run"
    up = procs.start("up", "--config", str(config), "--frames", "4000", "--subtask", "M1S1", "--workers", "1",
                     "--envs-per-worker", "8", "--no-progress", "--listen", endpoint, "--run-dir", str(run_dir), name="up")
    session = connect_to_up(endpoint, up, procs)
    rewards, episodes, lock = [], [], threading.Lock()

    def on_trajectory(sample) -> None:
        with lock:
            rewards.append(messages.decode(sample.payload.to_bytes(), messages.Trajectory).rollout().rewards)

    def on_episode(sample) -> None:
        with lock:
            episodes.append(messages.decode(sample.payload.to_bytes(), messages.Episode))

    try:
        session.declare_subscriber(topics.trajectories("default"), on_trajectory)
        session.declare_subscriber(topics.episodes("default"), on_episode)
        assert up.wait(150) == 0, procs.log(up)
    finally:
        session.close()
    trained = np.concatenate([r.ravel() for r in rewards])
    # The env rewards only a success (at most 1, once an episode); the bonus, every step; the penalty, a wrong end.
    assert len(trained) >= 1000 and (trained > 0).mean() > 0.85 and trained.max() <= 1.05
    assert trained.min() < 0  # a wrong end: the bonus (at most 0.05) less the penalty
    failed = [e for e in episodes if not e.success]  # with the bonus in their returns, these would be > 0
    assert failed and all(e.ret == 0 for e in failed) and all(0 < e.ret <= 1 for e in episodes if e.success)
    env = load_torch(run_dir / run_folder.CHECKPOINT)["env"]
    assert env["count_bonus"] == "0.05" and env["wrong_end_penalty"] == "0.2" and env["room_bonus"] == "0.1"
    worker_env = json.loads((run_dir / run_folder.CONFIG).read_text())["worker"]["env"]
    assert worker_env["count_bonus"] == 0.05 and worker_env["wrong_end_penalty"] == 0.2 and worker_env["room_bonus"] == 0.1
