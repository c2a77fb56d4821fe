"""`tscl bench learner` feeds recorded rollouts to a real learner process and reports its rate."""

import pytest

from lab.bench_learner import BenchLearnerConfig, record, run

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


def test_learner_consumes_replayed_rollouts_in_both_modes():
    cfg = BenchLearnerConfig(envs=4, rollouts=4, frames=1600, repeats=1)
    assert [t.rollout().frames for t in record(cfg)] == [20] * 4
    results = run(cfg)
    for mode in ("sync", "async"):
        r = results[mode]
        assert r["frames"] >= 1600 and r["fps"] > 0
    assert results["sync"]["updates"] == results["sync"]["frames"] // 20  # one replayed rollout per sync update


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="bench.modes"):
        BenchLearnerConfig(modes=("fast",))
