"""[env] count_bonus: an episodic count bonus on the learner's rewards, never on returns or successes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from gymnasium.envs.registration import register, registry

from common.env.factory import EnvConfig, check_contract, check_same, make_env, record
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


def test_env_slots_train_on_the_bonus_and_report_the_envs_returns():
    runs = {}
    for coef in (0.0, 0.05):
        slots = EnvSlots(4, "M1S1", seed=3, make_env=lambda s, c=coef: make_env(EnvConfig(count_bonus=c), s))
        rng = np.random.default_rng(1)
        rewards, ended = [], []
        for _ in range(200):
            r, _, e = slots.step(rng.integers(5, size=4))
            rewards.append(r)
            ended += e
        runs[coef] = np.array(rewards), ended
    (plain, plain_ends), (bonused, bonused_ends) = runs[0.0], runs[0.05]
    assert plain_ends and [(e.ret, e.success, e.length) for e in plain_ends] == \
        [(e.ret, e.success, e.length) for e in bonused_ends]
    extra = bonused - plain
    assert extra.min() > 0 and extra.max() == pytest.approx(0.05)


def test_the_record_names_the_bonus_and_other_processes_refuse_another():
    assert "count_bonus" not in record(EnvConfig())  # as in runs from before the bonus: their records still match
    ours = record(EnvConfig(count_bonus=0.01))
    check_same(ours, record(EnvConfig(count_bonus=0.01)), "same")
    for other in (EnvConfig(), EnvConfig(count_bonus=0.02)):
        with pytest.raises(ValueError, match="^env.count_bonus: the learner's weights are for another environment"):
            check_same(ours, record(other), "the learner's weights")
    for bad in (-0.1, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match="env.count_bonus must be a finite number >= 0"):
            EnvConfig(count_bonus=bad)


def test_an_env_without_an_agent_position_cannot_take_the_bonus(tmp_path):
    env_id = "TsclTestNoAgentPos-v0"
    if env_id not in registry:
        register(id=env_id, entry_point=_Odd.Base)
    grid = tmp_path / "odd.toml"
    grid.write_text(f'subtasks = ["{env_id}"]\ntarget = "{env_id}"\n\n[trajectories]\nA = ["{env_id}"]\n')
    check_contract(EnvConfig(grid_file=str(grid)), ModelConfig(n_actions=7))
    with pytest.raises(ValueError, match=f"env: {env_id} has no agent_pos .* env.count_bonus needs one"):
        check_contract(EnvConfig(grid_file=str(grid), count_bonus=0.01), ModelConfig(n_actions=7))
    check_contract(EnvConfig(grid_file=str(Path(__file__).parents[1] / "common/env/grids/babyai.toml"), count_bonus=0.01),
                   ModelConfig(n_actions=7))


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_tscl_up_trains_on_the_bonus_while_episodes_report_the_envs_returns(procs, endpoint, tmp_path):
    import json
    import threading

    from common.runtime import run_folder
    from common.runtime.checkpoint import load_torch
    from common.wire import messages, topics
    from tests.conftest import connect_to_up

    config = tmp_path / "bonus.toml"
    config.write_text("[env]\ncount_bonus = 0.05\n")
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
    # The env rewards only a success (at most 1, once an episode); the bonus, every step.
    assert len(trained) >= 1000 and (trained > 0).mean() > 0.95 and trained.max() <= 1.05
    failed = [e for e in episodes if not e.success]  # with the bonus in their returns, these would be > 0
    assert failed and all(e.ret == 0 for e in failed) and all(0 < e.ret <= 1 for e in episodes if e.success)
    assert load_torch(run_dir / run_folder.CHECKPOINT)["env"]["count_bonus"] == "0.05"
    assert json.loads((run_dir / run_folder.CONFIG).read_text())["worker"]["env"]["count_bonus"] == 0.05
