"""outcomes.md: how each sweep run's held-out episodes ended at its latest evaluation."""

from __future__ import annotations

import pytest

from lab.sweep import outcomes

pytestmark = pytest.mark.timeout(30)


def counts(success, wrong_object, wrong_appliance, timeout, *, same=(0, 0), switch=(0, 0), needed=(0, 0), closed=None):
    """An evaluation's counts for one policy: overall, and per facet value {outcome: n} (success, others)."""
    def split(ok, bad, bad_outcome):
        return {"success": ok, bad_outcome: bad}

    return {"episodes": success + wrong_object + wrong_appliance + timeout,
            "all": {"success": success, "wrong_object": wrong_object, "wrong_appliance": wrong_appliance,
                    "timeout": timeout, "failure": 0},
            "target_room": {"same": split(same[0], same[1], "timeout"), "other": split(1, 9, "timeout")},
            "kind": {"switch": split(switch[0], switch[1], "wrong_appliance"), "fetch": split(1, 1, "timeout")},
            "room_word": {"needed": split(needed[0], needed[1], "wrong_appliance"), "not_needed": split(1, 1, "timeout")},
            # Evaluations from before the doors facet have none: their columns show "-".
            **({} if closed is None else {"doors": {"none": split(*same, "timeout"), "open": split(1, 3, "timeout"),
                                                     "closed": split(closed[0], closed[1], "timeout")}})}


def test_each_run_shows_its_latest_evaluation_with_the_facets_that_fail():
    early = {"frames": 250_000, "outcomes": {"M3S3": {"sampled": counts(1, 1, 1, 7)}}}
    late = {"frames": 500_000, "outcomes": {"M3S3": {"greedy": counts(2, 0, 0, 8, same=(2, 2)),
                                                      "sampled": counts(5, 2, 1, 2, same=(3, 1), switch=(1, 3), needed=(1, 1), closed=(0, 2))}}}
    text = outcomes.markdown([("a2c-M3S3-s0", "M3S3", [early, late]), ("new-M3S3-s0", "M3S3", [])])
    rows = [line for line in text.splitlines() if line.startswith("| a2c")]
    assert rows == ["| a2c-M3S3-s0 | 500,000 | greedy | 10 | 20% | 0% | 0% | 80% | 50% of 4 | 10% of 10 | - | - | - | - |",
                    "| a2c-M3S3-s0 | 500,000 | sampled | 10 | 50% | 20% | 10% | 20% | 75% of 4 | 10% of 10 | 25% of 4 | 0% of 2 "
                    "| 75% of 4 | 50% of 2 |"]
    assert "| open doors: success | closed doors: success |" in text.splitlines()[0]
    assert "new-M3S3-s0" not in text  # no evaluation yet
    assert "failure" not in text.splitlines()[0]  # a household run never fails undescribed


def test_a_level_without_facets_shows_its_failures_and_dashes():
    level = {"frames": 100_000, "outcomes": {"BabyAI-GoToLocal-v0": {"sampled": {
        "episodes": 10, "all": {"success": 6, "wrong_object": 0, "wrong_appliance": 0, "timeout": 1, "failure": 3}}}}}
    text = outcomes.markdown([("recipe-BabyAI-GoToLocal-v0-s0", "BabyAI-GoToLocal-v0", [level])])
    assert "| failure |" in text.splitlines()[0]
    assert "| recipe-BabyAI-GoToLocal-v0-s0 | 100,000 | sampled | 10 | 60% | 0% | 0% | 10% | 30% | - | - | - | - | - | - |" in text
