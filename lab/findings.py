"""The paper's four findings (its section "Experimental Results"), each as tests on a suite's runs, and a verdict.

What the paper says, and how it is tested here (per seed, paired: runs of one seed share the
initial weights and the evaluation seeds):

- trajectory (fig. 4): A, B and C all outperform the baseline, and B is the best of them.
- pacing (fig. 5): a moderate pacing (400K or 500K a subtask, the better of the two here) is
  best, and it outperforms the baseline.
- ordering (fig. 6): "anti" gives a small gain over the baseline; "random" is comparable to
  the regular order.
- teacher (fig. 7): the Online, Window and Sampling teachers match manual B with the same
  frames before the target, and outperform the baseline.

"X outperforms Y" is a paired t-test of X - Y; "X matches Y" is a paired equivalence test
(TOST) within `MARGIN`. The p-values of a suite's findings are corrected together (Holm).
Verdicts: *reproduced* (significant in the paper's direction; equivalent for a match, even
where a difference smaller than the margin is also significant), *opposite* (significant the
other way; for a match, a significant difference not shown equivalent), *not
reproduced* (no significant difference where the paper has one), *inconclusive* (a match
neither shown nor refuted), and *not yet* while fewer than `stats.MIN_SEEDS` (3) seeds are paired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lab import stats

MARGIN = 0.05
"""Equivalence margin for "matches": 0.05 of mean success (AUC), or of final success."""
ALPHA = 0.05


@dataclass(frozen=True)
class Claim:
    text: str
    """What the paper says, briefly."""
    kind: str
    """better (x over each of `than`) or matches (x within MARGIN of each of `than`)."""
    x: str
    than: tuple[str, ...]


def claims(suite: str, metrics: dict) -> list[Claim]:
    """The paper's claims for a suite; the pacing claims test the better moderate pacing of `metrics`."""
    if suite == "trajectory":
        return [Claim(f"trajectory {t} outperforms the baseline", "better", t, ("baseline",)) for t in "ABC"] + [
            Claim("trajectory B is the best of A, B and C", "better", "B", ("A", "C"))]
    if suite == "pacing":
        def mean_auc(c):
            values = [v for v in metrics.get(c, {}).get("auc", []) if math.isfinite(v)]
            return sum(values) / len(values) if values else -math.inf
        moderate = max(("pace400K", "pace500K"), key=mean_auc)
        return [Claim(f"a moderate pacing ({moderate[4:]}, the better of 400K and 500K) is the best", "better", moderate,
                      ("pace300K", "pace600K")),
                Claim(f"the moderate pacing ({moderate[4:]}) outperforms the baseline", "better", moderate, ("baseline",))]
    if suite == "ordering":
        return [Claim("the anti curriculum gives a (small) gain over the baseline", "better", "anti", ("baseline",)),
                Claim("the random order is comparable to the regular one", "matches", "random", ("regular",))]
    if suite == "teacher":
        return [Claim(f"the {t} teacher matches manual B", "matches", t, ("manualB",)) for t in ("online", "window", "sampling")] + [
            Claim(f"the {t} teacher outperforms the baseline", "better", t, ("baseline",)) for t in ("online", "window", "sampling")]
    return []


def _by_seed(metrics: dict, condition: str, key: str) -> dict:
    m = metrics.get(condition, {})
    return dict(zip(m.get("seed", []), m.get(key, [])))


def verdicts(suite: str, metrics: dict, key: str, planned: dict[str, int] | None = None) -> list[dict]:
    """Per claim: its comparisons (test, Holm-corrected p, paired seeds) on metric `key`, and the verdict.

    With `planned` (seeds planned per condition), a verdict on fewer seeds than planned says "so far".
    """
    rows = []
    for c in claims(suite, metrics):
        comps = []
        for y in c.than:
            a, b = _by_seed(metrics, c.x, key), _by_seed(metrics, y, key)
            diff = stats.paired_test(a, b)
            equiv = stats.paired_equivalence(a, b, MARGIN) if c.kind == "matches" else None
            comps.append({"than": y, "n": diff.n, "diff": diff, "equiv": equiv})
        rows.append({"claim": c, "comparisons": comps})
    # Holm over every p-value the suite's findings use: the differences, and the equivalences.
    tests = [(comp, "diff") for r in rows for comp in r["comparisons"]] + [
        (comp, "equiv") for r in rows for comp in r["comparisons"] if comp["equiv"] is not None]
    for (comp, which), p in zip(tests, stats.holm([comp[which].p for comp, which in tests])):
        comp[f"{which}_holm"] = p
    for r in rows:
        n = min(c["n"] for c in r["comparisons"])
        r["verdict"] = _verdict(r["claim"], r["comparisons"], n)
        want = min((planned or {}).get(name, 0) for name in (r["claim"].x, *r["claim"].than))
        if n >= stats.MIN_SEEDS and n < want:
            r["verdict"] += f", so far ({n} of {want} seeds)"
    return rows


def _verdict(claim: Claim, comps: list[dict], n: int) -> str:
    """The verdict of a claim from its comparisons, `n` the fewest paired seeds among them."""
    if n < stats.MIN_SEEDS:
        return f"not yet ({_seeds(n)} paired; a verdict needs {stats.MIN_SEEDS})"
    differs = [c for c in comps if c["diff_holm"] < ALPHA]
    if claim.kind == "better":
        if any(c["diff"].diff < 0 for c in differs):
            return "opposite"
        return "reproduced" if len(differs) == len(comps) else "not reproduced"
    # Equal within the margin is what "matches" claims: a difference shown but smaller than the
    # margin (enough seeds detect any) does not refute it.
    if all(c["equiv_holm"] < ALPHA for c in comps):
        return "reproduced" + (" (a difference within the margin)" if differs else "")
    return "opposite (they differ)" if differs else "inconclusive (neither equal nor different)"


def _seeds(n: int) -> str:
    return f"{n} seed" + ("" if n == 1 else "s")


def _cell(comp: dict, labels: dict) -> str:
    d = comp["diff"]
    if not math.isfinite(d.p):
        return f"vs {labels.get(comp['than'], comp['than'])}: n/a ({_seeds(comp['n'])} paired)"
    text = (f"vs {labels.get(comp['than'], comp['than'])}: {d.diff:+.3f} [{d.lo:+.3f}, {d.hi:+.3f}], "
            f"Holm p{stats.p_text(comp['diff_holm'])}")
    if comp["equiv"] is not None:
        text += f", equivalent within ±{MARGIN}: Holm p{stats.p_text(comp['equiv_holm'])}"
    return text


def findings_markdown(suite: dict, metrics: dict) -> list[str]:
    """The '## The paper's findings' section of a suite's results table (empty for a suite without claims)."""
    if not claims(suite["suite"], metrics):
        return []
    labels = {c["name"]: c["label"] for c in suite["conditions"]}
    planned = {c["name"]: sum(r["condition"] == c["name"] for r in suite["runs"]) for c in suite["conditions"]}
    lines = ["## The paper's findings", "",
             "Each claim of the paper tested on this suite's finished runs, paired by seed: the mean difference "
             "[95% paired t interval] and its Holm-corrected p (over all the tests of this section); a claim that two "
             f"conditions match is an equivalence test (TOST) within ±{MARGIN}. Verdicts need {stats.MIN_SEEDS} paired seeds.", ""]
    for key, title in (("auc", "AUC (mean success over the budget)"), ("checkpoint", "final checkpoint success")):
        lines += [f"On the {title}:", "", "| the paper says | tests | verdict |", "|---|---|---|"]
        for r in verdicts(suite["suite"], metrics, key, planned):
            lines.append(f"| {r['claim'].text} | " + "; ".join(_cell(c, labels) for c in r["comparisons"]) +
                         f" | **{r['verdict']}** |")
        lines.append("")
    return lines
