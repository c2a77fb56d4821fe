"""The household env as a gymnasium env: API checks, determinism, pickling, truncation,
and agreement of the fast observation with minigrid's own."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from minigrid.core import constants as minigrid_constants
from minigrid.minigrid_env import MiniGridEnv

import common
from common.env import encoding
from common.env.household import Actions, HouseholdEnv
from common.env.subtasks import DEFAULT_GRID


@pytest.mark.parametrize("subtask", DEFAULT_GRID.ids)
def test_check_env_without_warnings(subtask):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # through gym.make so that the env has a spec and its other render modes get checked
        check_env(gym.make(common.ENV_ID, subtask=subtask).unwrapped)
        check_env(gym.make(common.ENV_ID, subtask=subtask, render_mode="rgb_array").unwrapped)


def test_registered_with_gymnasium():
    env = gym.make(common.ENV_ID, subtask="M2S1")
    obs, info = env.reset(seed=0)
    assert info["subtask"] == "M2S1"
    assert env.action_space == gym.spaces.Discrete(5)
    assert [a.name for a in Actions] == ["turn_left", "turn_right", "move_forward", "toggle", "pickup"]
    assert obs["image"].shape == (7, 7, 3) and obs["image"].dtype == np.uint8


def test_unknown_subtask_names_the_allowed_ones():
    with pytest.raises(ValueError, match="M1S1, M1S2"):
        HouseholdEnv(subtask="M9S9")


def _rollout(env, seed, actions):
    out = [env.reset(seed=seed)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(int(a))
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            out.append(env.reset())
    return out


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def test_same_seed_same_actions_same_everything():
    actions = np.random.default_rng(0).integers(0, 5, 600)
    a = _rollout(HouseholdEnv(), 11, actions)
    b = _rollout(HouseholdEnv(), 11, actions)
    assert _same(a, b)
    c = _rollout(HouseholdEnv(), 12, actions)
    assert not _same(a, c)


def test_pickle_round_trip_mid_episode():
    env = HouseholdEnv()
    env.reset(seed=5)
    for _ in range(3):
        env.step(Actions.turn_left)
    clone = pickle.loads(pickle.dumps(env))
    actions = np.random.default_rng(1).integers(0, 5, 300)
    out = []
    for e in (env, clone):
        steps = []
        for a in actions:
            step = e.step(int(a))
            steps.append(step)
            if step[2] or step[3]:
                steps.append(e.reset())
        out.append(steps)
    assert _same(out[0], out[1])


@pytest.mark.parametrize("limit", [1, 10])
def test_truncation_exactly_at_max_steps(limit):
    env = HouseholdEnv(max_steps=limit)
    obs, info = env.reset(seed=0)
    assert info["max_steps"] == limit
    for t in range(1, limit + 1):
        _, reward, terminated, truncated, info = env.step(Actions.turn_left)
        assert not terminated and reward == 0
        assert truncated == (t == limit)
    assert info == {"success": False, "outcome": "timeout"}


def test_default_max_steps_is_three_times_the_interior():
    env = HouseholdEnv()
    for seed in range(20):
        _, info = env.reset(seed=seed)
        interior = sum((r["width"] - 2) * (r["height"] - 2) for r in info["rooms"])
        assert info["max_steps"] == env.max_steps == 3 * interior


def test_no_info_keys_before_the_end():
    env = HouseholdEnv(max_steps=5)
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(Actions.turn_left)
    assert not (terminated or truncated) and info == {}


def test_reset_option_changes_subtask():
    env = HouseholdEnv(subtask="M1S1")
    _, info = env.reset(seed=0, options={"subtask": "M3S2"})
    assert info["subtask"] == "M3S2" and len(info["rooms"]) == 2


@pytest.mark.parametrize("subtask", ["M1S1", "M3S3"])
def test_fast_observation_equals_minigrid_gen_obs(subtask):
    env = HouseholdEnv(subtask=subtask)
    rng = np.random.default_rng(2)
    checked = 0
    for seed in range(60):
        obs, _ = env.reset(seed=seed)
        for _ in range(150):
            ref = MiniGridEnv.gen_obs(env)
            assert np.array_equal(obs["image"], ref["image"]), (seed, env.step_count)
            assert obs["direction"] == ref["direction"] and obs["mission"] == ref["mission"]
            checked += 1
            obs, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
            if terminated or truncated:
                assert np.array_equal(obs["image"], MiniGridEnv.gen_obs(env)["image"])
                break
    assert checked > 1000


def test_encoding_table_extends_minigrid():
    for name, idx in minigrid_constants.OBJECT_TO_IDX.items():
        assert encoding.OBJECT_TO_IDX[name] == idx
    assert encoding.COLOR_TO_IDX == minigrid_constants.COLOR_TO_IDX
    for name, idx in minigrid_constants.STATE_TO_IDX.items():
        assert encoding.STATE_TO_IDX[name] == idx
    values = list(encoding.OBJECT_TO_IDX.values())
    assert sorted(values) == list(range(len(values)))  # dense, no collisions
    assert encoding.N_TYPES == 28 and encoding.N_COLORS == 6 and encoding.N_STATES == 5
    for t in encoding.OBJECT_TYPES + encoding.FURNITURE_TYPES:
        assert encoding.OBJECT_TO_IDX[t] >= len(minigrid_constants.OBJECT_TO_IDX)


def test_observed_codes_stay_below_the_embedding_sizes():
    env = HouseholdEnv()
    rng = np.random.default_rng(3)
    seen = np.zeros((3, 256), bool)
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        for _ in range(100):
            for ch in range(3):
                seen[ch, obs["image"][:, :, ch].ravel()] = True
            obs, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
            if terminated or truncated:
                break
    limits = (encoding.N_TYPES, encoding.N_COLORS, encoding.N_STATES)
    for ch, limit in enumerate(limits):
        assert not seen[ch, limit:].any()
    assert seen[2, encoding.STATE_TO_IDX["off"]]


def test_import_common_is_cheap():
    """Registering the env, the encoding table and the tokenizer must not load minigrid/pygame."""
    import subprocess
    import sys

    code = ("import sys, common, common.env.encoding, common.env.tokenizer, common.env.subtasks, gymnasium;"
            "assert common.ENV_ID in gymnasium.registry;"
            "bad = [m for m in ('minigrid', 'pygame', 'common.env.household') if m in sys.modules];"
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
