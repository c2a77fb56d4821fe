"""Mission templates and sampling: which object or appliance is the target, and the words.

Ten templates (paper section 2.1): six fetch, four switch. Every switch template names the
room; each room holds at most one light and one TV, so a switch mission is never ambiguous.

Ambiguity rule for fetch: the words of a mission (colour, type and, if the template has one,
room) match exactly one object. It holds by construction rather than by resampling: the
target's colour and type are drawn first, then each distractor is drawn among the
descriptions that do not collide with the target (anywhere in the house for a template
without a room, in the target's room for a template with one). Duplicates of the target in
other rooms therefore occur only with a template that names the room.

Geometry is not this module's business: the environment places the objects and tells it in
which room each one stands.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Protocol, Sequence

TEMPLATES: dict[str, str] = {
    "fetch1": "get the {color} {object}",
    "fetch2": "pick up the {color} {object}",
    "fetch3": "find the {color} {object}",
    "fetch4": "fetch the {color} {object} in the {room}",
    "fetch5": "bring me the {color} {object} from the {room}",
    "fetch6": "go to the {room} and get the {color} {object}",
    "switch1": "please switch on the {appliance} in the {room}",
    "switch2": "turn on the {appliance} in the {room}",
    "switch3": "switch the {room} {appliance} on",
    "switch4": "go to the {room} and turn on the {appliance}",
}
FETCH_TEMPLATES = tuple(t for t in TEMPLATES if t.startswith("fetch"))
SWITCH_TEMPLATES = tuple(t for t in TEMPLATES if t.startswith("switch"))

ROOM_WORDS = {"living_room": "living room", "kitchen": "kitchen", "bedroom": "bedroom",
              "bathroom": "bathroom"}
APPLIANCE_WORDS = {"tv": "tv", "light": "light"}


class MissionLevelLike(Protocol):
    """What sampling needs from a mission level (common.env.subtasks.MissionLevel)."""

    fetch_prob: float
    object_types: tuple[str, ...]
    colors: tuple[str, ...]
    templates: tuple[str, ...]


@dataclass(frozen=True)
class Mission:
    """A sampled mission.

    kind: "fetch" or "switch".
    template: a key of TEMPLATES.
    text: the mission string given to the agent.
    target: index of the target in the object list (fetch) or appliance list (switch).
    objects: (type, colour) of every object, in the order of the rooms given.
    """

    kind: str
    template: str
    text: str
    target: int
    objects: tuple[tuple[str, str], ...]


def names_room(template: str) -> bool:
    return "{room}" in TEMPLATES[template]


def sample_mission(
    rng: random.Random,
    level: MissionLevelLike,
    object_rooms: Sequence[str],
    appliances: Sequence[tuple[str, str]],
) -> Mission:
    """Draw a mission and the descriptions of the objects.

    object_rooms: the room type of each placed object (the target is one of them for fetch).
    appliances: (appliance type, room type) of every light and TV in the house.
    """
    combos = [(t, c) for t in level.object_types for c in level.colors]
    fetch = [t for t in level.templates if t in FETCH_TEMPLATES]
    switch = [t for t in level.templates if t in SWITCH_TEMPLATES]
    if not switch or not appliances or (fetch and rng.random() < level.fetch_prob):
        return _sample_fetch(rng, combos, fetch, object_rooms)
    template = rng.choice(switch)
    target = rng.randrange(len(appliances))
    kind, room = appliances[target]
    text = TEMPLATES[template].format(appliance=APPLIANCE_WORDS[kind], room=ROOM_WORDS[room])
    objects = tuple(rng.choice(combos) for _ in object_rooms)
    return Mission("switch", template, text, target, objects)


def _sample_fetch(
    rng: random.Random,
    combos: list[tuple[str, str]],
    templates: list[str],
    object_rooms: Sequence[str],
) -> Mission:
    template = rng.choice(templates)
    target = rng.randrange(len(object_rooms))
    described = rng.choice(combos)
    others = [c for c in combos if c != described]
    target_room = object_rooms[target]
    with_room = names_room(template)
    objects = []
    for i, room in enumerate(object_rooms):
        if i == target:
            objects.append(described)
        elif with_room and room != target_room:
            objects.append(rng.choice(combos))
        else:
            objects.append(rng.choice(others))
    object_type, color = described
    text = TEMPLATES[template].format(color=color, object=object_type,
                                      room=ROOM_WORDS[target_room])
    return Mission("fetch", template, text, target, tuple(objects))
