"""The paper's findings as verdicts, on synthetic suites whose curves we choose."""

from __future__ import annotations

import pytest

from lab import experiment as ex
from lab import findings, plots
from tests.test_plots import make_suite


def verdicts(tmp_path, suite, midpoints, seeds=4, key="auc"):
    loaded = plots.load_suite(make_suite(tmp_path, suite, midpoints, seeds=seeds))
    return {r["claim"].text: r["verdict"] for r in findings.verdicts(suite, plots.condition_metrics(loaded), key)}


def test_trajectory_claims_reproduced_where_the_curves_say_so(tmp_path):
    # Earlier midpoint = learnt sooner = larger AUC; B earliest, as in the paper.
    v = verdicts(tmp_path, "trajectory", {"baseline": 0.6, "A": 0.4, "B": 0.2, "C": 0.45})
    assert set(v.values()) == {"reproduced"}, v


def test_a_curriculum_worse_than_the_baseline_is_the_opposite_and_a_tie_is_not_reproduced(tmp_path):
    v = verdicts(tmp_path, "trajectory", {"baseline": 0.5, "A": 0.5, "B": 0.3, "C": 0.7})
    assert v["trajectory C outperforms the baseline"] == "opposite"
    assert v["trajectory A outperforms the baseline"] == "not reproduced"
    assert v["trajectory B outperforms the baseline"] == "reproduced"
    assert v["trajectory B is the best of A, B and C"] == "reproduced"


def test_ordering_comparable_is_an_equivalence_not_a_missing_difference(tmp_path):
    v = verdicts(tmp_path, "ordering", {"baseline": 0.5, "regular": 0.3, "anti": 0.5, "random": 0.3})
    assert v["the random order is comparable to the regular one"] == "reproduced"
    assert v["the anti curriculum gives a (small) gain over the baseline"] == "not reproduced"
    far = verdicts(tmp_path / "far", "ordering", {"baseline": 0.5, "regular": 0.3, "anti": 0.4, "random": 0.7})
    assert far["the random order is comparable to the regular one"] == "opposite (they differ)"
    assert far["the anti curriculum gives a (small) gain over the baseline"] == "reproduced"


def test_pacing_takes_the_better_moderate_pacing_and_needs_it_above_both_extremes(tmp_path):
    v = verdicts(tmp_path, "pacing", {"baseline": 0.6, "pace300K": 0.45, "pace400K": 0.35, "pace500K": 0.25,
                                      "pace600K": 0.4})
    assert v == {"a moderate pacing (500K, the better of 400K and 500K) is the best": "reproduced",
                 "the moderate pacing (500K) outperforms the baseline": "reproduced"}
    v = verdicts(tmp_path / "extreme", "pacing", {"baseline": 0.6, "pace300K": 0.2, "pace400K": 0.35, "pace500K": 0.4,
                                                  "pace600K": 0.45})
    assert v["a moderate pacing (400K, the better of 400K and 500K) is the best"] == "opposite"


def test_teachers_match_manual_b_only_when_equal_within_the_margin(tmp_path):
    v = verdicts(tmp_path, "teacher", {"baseline": 0.6, "manualB": 0.3, "online": 0.3, "window": 0.45,
                                       "sampling": 0.31, "uniform": 0.5})
    assert v["the online teacher matches manual B"] == "reproduced"
    assert v["the sampling teacher matches manual B"] == "reproduced"
    assert v["the window teacher matches manual B"] == "opposite (they differ)"
    assert all(v[f"the {t} teacher outperforms the baseline"] == "reproduced" for t in ("online", "window", "sampling"))


@pytest.mark.parametrize("diff_holm, equiv_holm, verdict", [
    (0.5, 0.01, "reproduced"),
    (0.01, 0.01, "reproduced (a difference within the margin)"),  # shown different, and by less than the margin
    (0.01, 0.5, "opposite (they differ)"),
    (0.5, 0.5, "inconclusive (neither equal nor different)"),
])
def test_a_match_is_judged_by_equivalence_first(diff_holm, equiv_holm, verdict):
    claim = findings.Claim("x matches y", "matches", "x", ("y",))
    comp = {"than": "y", "n": 5, "diff": None, "diff_holm": diff_holm, "equiv_holm": equiv_holm}
    assert findings._verdict(claim, [comp], 5) == verdict


def test_no_verdict_before_three_paired_seeds(tmp_path):
    v = verdicts(tmp_path, "trajectory", {"baseline": 0.6, "A": 0.4, "B": 0.2, "C": 0.45}, seeds=2)
    assert set(v.values()) == {"not yet (2 seeds paired; a verdict needs 3)"}
    # The final checkpoint was not evaluated in these folders: no pairs at all.
    v = verdicts(tmp_path / "k", "trajectory", {"baseline": 0.6, "A": 0.4, "B": 0.2, "C": 0.45}, key="checkpoint")
    assert set(v.values()) == {"not yet (0 seeds paired; a verdict needs 3)"}


@pytest.mark.parametrize("suite", ["trajectory", "pacing", "ordering", "teacher"])
def test_every_suite_table_has_its_findings_section(tmp_path, suite):
    midpoints = {c.name: 0.5 for c in ex.conditions(suite, 0.01)}
    table = plots.results_markdown(plots.load_suite(make_suite(tmp_path, suite, midpoints, seeds=3)))
    section = table.split("## The paper's findings")[1]
    assert "On the AUC" in section and "On the final checkpoint success" in section
    assert len([line for line in section.splitlines() if line.startswith("| ") and "**" in line]) == \
        2 * len(findings.claims(suite, {}))


def test_a_verdict_on_fewer_seeds_than_planned_says_so_far(tmp_path):
    suite_dir = make_suite(tmp_path, "trajectory", {"baseline": 0.6, "A": 0.4, "B": 0.2, "C": 0.45}, seeds=4)
    (suite_dir / "A-s3" / "eval.csv").unlink()  # A's last seed is still training
    loaded = plots.load_suite(suite_dir)
    planned = {c["name"]: 4 for c in loaded["conditions"]}
    v = {r["claim"].text: r["verdict"] for r in findings.verdicts("trajectory", plots.condition_metrics(loaded), "auc", planned)}
    assert v["trajectory A outperforms the baseline"] == "reproduced, so far (3 of 4 seeds)"
    assert v["trajectory B outperforms the baseline"] == "reproduced"
    assert "so far (3 of 4 seeds)" in plots.results_markdown(loaded)
