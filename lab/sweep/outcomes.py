"""outcomes.md: how each run's held-out episodes ended at its latest evaluation, what still fails.

From each run folder's eval.jsonl (`outcomes`, counted by `common.rl.outcomes`), one row per run and
policy: the share of every outcome, and the facets the household's diagnosis reads (the target
in the agent's start room or in another, behind open doors or a closed one, switch missions,
missions whose room word is needed).
An environment that does not describe its episodes (a BabyAI level) has no facets: "-".
"""

from __future__ import annotations

from pathlib import Path

from common.rl.outcomes import HOUSEHOLD_OUTCOMES, OUTCOMES

POLICIES = ("greedy", "sampled")
COLUMNS = (("target_room", "same", "success"), ("target_room", "other", "success"),
           ("doors", "open", "success"), ("doors", "closed", "success"),
           ("kind", "switch", "wrong_appliance"), ("room_word", "needed", "wrong_appliance"))
"""(facet, value, outcome): the share of that outcome among the episodes of that facet value."""


def _share(by_outcome: dict[str, int] | None, outcome: str, of: bool = True) -> str:
    n = sum(by_outcome.values()) if by_outcome else 0
    return (f"{by_outcome.get(outcome, 0) / n:.0%}" + (f" of {n}" if of else "")) if n else "-"


def markdown(runs: list[tuple[str, str, list[dict]]]) -> str:
    """The table of `runs`: (run name, subtask, its eval rows in frame order); a run without an
    evaluation with outcomes is left out."""
    shown = [o for o in OUTCOMES if o in HOUSEHOLD_OUTCOMES or any(
        r[-1].get("outcomes", {}).get(s, {}).get(p, {}).get("all", {}).get(o) for _, s, r in runs if r for p in POLICIES)]
    head = ["run", "frames", "policy", "episodes", *(o.replace("_", " ") for o in shown),
            *(f"{value} {facet.replace('_', ' ')}: {outcome.replace('_', ' ')}" for facet, value, outcome in COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name, subtask, rows in runs:
        last = next((r for r in reversed(rows) if subtask in r.get("outcomes", {})), None)
        if last is None:
            continue
        for policy in POLICIES:
            counts = last["outcomes"][subtask].get(policy)
            if counts is None:
                continue
            facets = [_share(counts.get(facet, {}).get(value), outcome) for facet, value, outcome in COLUMNS]
            lines.append(f"| {name} | {last['frames']:,} | {policy} | {counts['episodes']} | "
                         + " | ".join(_share(counts["all"], o, of=False) for o in shown)
                         + " | " + " | ".join(facets) + " |")
    return ("\n".join(lines) + "\n\nEach run's latest evaluation on held-out episodes (a part-trained run's so far): the "
            "share of each outcome, then the share of an outcome among the episodes of one facet (of how many). same/other "
            "target room: the target starts in the agent's start room or not; switch kind: switch-on missions; needed "
            "room word: missions whose room word is what tells the target apart (docs/metrics.md).\n")


def write(out: Path, runs: list[tuple[str, str, list[dict]]]) -> None:
    from common.runtime.checkpoint import write_atomic

    write_atomic(Path(out) / "outcomes.md", markdown(runs).encode(), sync=False)
