"""How evaluation episodes end, by facet: what an episode's reset info and last step say -> a record;
records -> counts.

Pure functions over plain data, for `common.rl.evaluation.evaluate`. The household environment
describes each episode in its reset info (mission kind, target and its room, rooms, objects,
appliances, the agent's start) and names its end in the last step's info (`outcome`). An
environment that does neither (a BabyAI level) still counts: its episodes end in success,
failure or timeout, read from the step info's `success` (else a positive reward) and the
truncation, and they have no facets.

Facets (docs/metrics.md):
  kind        fetch or switch
  target_room same: the target starts in the agent's start room; other: elsewhere
  room_word   needed: the mission's room word is what tells the target apart (switch: an appliance
              of the target's type is in another room; fetch: an object of the target's colour and
              type is elsewhere in the house, which the ambiguity rule of common.env.missions allows
              only for templates that name the room); not_needed otherwise
  rooms       1..4, the rooms of the house
  doors       the doors between the agent's start room and the target's, as the episode starts: none (the
              same room), open (every one open), closed (at least one closed: the agent must toggle it);
              only where the reset info lists the doors
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

HOUSEHOLD_OUTCOMES = ("success", "wrong_object", "wrong_appliance", "timeout")
"""How a household episode ends (HouseholdEnv.step's info["outcome"])."""
OUTCOMES = (*HOUSEHOLD_OUTCOMES, "failure")
"""Every outcome counted; `failure` is an undescribed environment's end that is neither success nor timeout."""
FACETS: dict[str, tuple[str, ...]] = {
    "kind": ("fetch", "switch"),
    "target_room": ("same", "other"),
    "room_word": ("needed", "not_needed"),
    "rooms": ("1", "2", "3", "4"),
    "doors": ("none", "open", "closed"),
}
"""Each facet's values, in the order tables show them."""
_DESCRIPTION_KEYS = ("mission_kind", "target", "rooms", "objects", "appliances", "agent")


@dataclass(frozen=True, kw_only=True)
class Record:
    """One episode's end and facets (each facet None for an environment that does not describe its episodes)."""

    outcome: str
    """One of OUTCOMES."""
    kind: str | None = None
    """fetch or switch."""
    target_room: str | None = None
    """same (the target starts in the agent's start room) or other."""
    room_word: str | None = None
    """needed or not_needed."""
    rooms: str | None = None
    """Rooms in the house, "1".."4"."""
    doors: str | None = None
    """none, open or closed: the doors on the way from the start room to the target's."""

    def facet(self, name: str) -> str | None:
        return getattr(self, name)


def outcome_of(info: dict, reward: float, truncated: bool) -> str:
    """The end of an episode from its last step: the env's own outcome where it names a household one,
    else success (info's `success`, or a positive reward), timeout (truncated) or failure."""
    named = info.get("outcome")
    if named in HOUSEHOLD_OUTCOMES:
        return named
    if info.get("success", reward > 0):
        return "success"
    return "timeout" if truncated else "failure"


def record(reset_info: Any, final_info: dict, reward: float, truncated: bool) -> Record:
    """The record of one episode from its reset info and its last step (info, reward, truncation)."""
    outcome = outcome_of(final_info, reward, truncated)
    if not (isinstance(reset_info, dict) and all(k in reset_info for k in _DESCRIPTION_KEYS)
            and reset_info["mission_kind"] in FACETS["kind"]):
        return Record(outcome=outcome)
    rooms, target = reset_info["rooms"], reset_info["target"]
    start = _room_of(rooms, reset_info["agent"]["pos"])
    return Record(outcome=outcome, kind=reset_info["mission_kind"],
                  target_room="same" if start == target["room"] else "other",
                  room_word="needed" if _needs_room_word(reset_info) else "not_needed",
                  rooms=str(len(rooms)) if str(len(rooms)) in FACETS["rooms"] else None,
                  doors=_doors_on_way(rooms, reset_info["doors"], start, target["room"])
                  if isinstance(reset_info.get("doors"), list) else None)


def _room_of(rooms: list[dict], pos: list[int]) -> str | None:
    """The type of the room whose inside (walls excluded: rooms share them) holds `pos`."""
    x, y = pos
    for r in rooms:
        (left, top), w, h = r["top_left"], r["width"], r["height"]
        if left < x < left + w - 1 and top < y < top + h - 1:
            return r["type"]
    return None


def _doors_on_way(rooms: list[dict], doors: list[dict], start: str | None, goal: str) -> str | None:
    """none, open or closed: the doors on the one way through the house's tree of rooms from `start` to
    `goal` (None where the start is in no room or no way joins them)."""
    if start == goal:
        return "none"
    links: dict[str, list[tuple[str, bool]]] = {}
    for d in doors:
        (x, y), is_open = d["pos"], bool(d["open"])
        # A door joins the two rooms whose insides hold its neighbours across the wall.
        for a, b in (((x - 1, y), (x + 1, y)), ((x, y - 1), (x, y + 1))):
            ra, rb = _room_of(rooms, list(a)), _room_of(rooms, list(b))
            if ra is not None and rb is not None and ra != rb:
                links.setdefault(ra, []).append((rb, is_open))
                links.setdefault(rb, []).append((ra, is_open))
    closed_on_way = {start: False}
    frontier = [start]
    while frontier:
        room = frontier.pop()
        for nxt, is_open in links.get(room, ()):
            if nxt not in closed_on_way:
                closed_on_way[nxt] = closed_on_way[room] or not is_open
                frontier.append(nxt)
    if goal not in closed_on_way:
        return None
    return "closed" if closed_on_way[goal] else "open"


def _needs_room_word(info: dict) -> bool:
    """Does anything but the room word tell the target from another thing the words describe?"""
    target = info["target"]
    if info["mission_kind"] == "switch":
        return any(a["type"] == target["type"] and a["room"] != target["room"] for a in info["appliances"])
    return any(o["type"] == target["type"] and o["color"] == target["color"] and o["pos"] != target["pos"]
               for o in info["objects"])


def count(records: Iterable[Record]) -> dict[str, Any]:
    """Counts of each outcome: over every episode ("all", every outcome), and per value of each facet that the
    episodes have (the household outcomes; a facet no episode has is left out):
    {"episodes": n, "all": {outcome: n}, facet: {value: {outcome: n}}} (JSON-able)."""
    records = list(records)
    counts: dict[str, Any] = {"episodes": len(records), "all": dict.fromkeys(OUTCOMES, 0)}
    for r in records:
        counts["all"][r.outcome] += 1
    for name, values in FACETS.items():
        described = [r for r in records if r.facet(name) is not None]
        if not described:
            continue
        table = counts[name] = {v: dict.fromkeys(HOUSEHOLD_OUTCOMES, 0) for v in values}
        for r in described:
            if r.outcome in HOUSEHOLD_OUTCOMES:
                table[r.facet(name)][r.outcome] += 1
    return counts


def flat_names() -> tuple[str, ...]:
    """Every name `flat` can give, in a fixed order: `all/<outcome>`, then `<facet>/<value>/<outcome>`."""
    return (*(f"all/{o}" for o in OUTCOMES),
            *(f"{name}/{v}/{o}" for name, values in FACETS.items() for v in values for o in HOUSEHOLD_OUTCOMES))


def flat(counts: dict[str, Any]) -> dict[str, int]:
    """`count`'s counts as flat names (those of `flat_names` that the counts have) -> count."""
    out = {f"all/{o}": n for o, n in counts["all"].items()}
    for name in FACETS:
        for v, by_outcome in counts.get(name, {}).items():
            out.update({f"{name}/{v}/{o}": n for o, n in by_outcome.items()})
    return out
