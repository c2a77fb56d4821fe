"""EnvSlots, the worker's environments: when a new assignment takes effect."""

from __future__ import annotations

import numpy as np

from common.env import tokenizer
from common.env.household import HouseholdEnv
from common.rl.rollout import EnvSlots

TURN_LEFT = np.zeros(2, np.int64)


def small(subtask: str) -> HouseholdEnv:
    return HouseholdEnv(subtask=subtask, max_steps=4)


def test_a_slot_that_has_not_stepped_runs_a_new_assignment_at_once():
    # A worker's slots reset before the teacher's first assignment comes: that episode must not
    # run the default subtask (M1S1) under a curriculum that starts elsewhere.
    slots = EnvSlots(2, "M1S1", seed=3, make_env=small)
    seeds = list(slots.seed)
    slots.assign(-1, "M3S3")
    assert slots.subtask == ["M3S3", "M3S3"] and slots.seed == seeds  # on the seeds the slots drew
    images, _, tokens = slots.observe()
    obs, _ = HouseholdEnv(subtask="M3S3").reset(seed=seeds[0])
    assert (images[0] == obs["image"]).all() and (tokens[0] == tokenizer.encode(obs["mission"])).all()


def test_a_slot_mid_episode_runs_a_new_assignment_from_its_next_episode():
    slots = EnvSlots(2, "M1S1", seed=3, make_env=small)
    slots.step(TURN_LEFT)
    slots.assign(0, "M3S3")
    assert slots.subtask == ["M1S1", "M1S1"] and slots.next_subtask == ["M3S3", "M1S1"]
    ended = [e for _ in range(3) for e in slots.step(TURN_LEFT)[2]]
    assert [(e.env, e.subtask, e.length) for e in ended] == [(0, "M1S1", 4), (1, "M1S1", 4)]  # not cut short
    assert slots.subtask == ["M3S3", "M1S1"]
