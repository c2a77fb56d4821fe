"""The names and codes of everything in the household, shared by the env, missions and model.

Room types and their furniture are paper table 1. Below is the one table of symbolic cell
codes.

Every cell of the 7x7 observation is ``(type, colour, state)``, minigrid-style. minigrid's
own indices are kept unchanged (so an agent or tool that knows minigrid reads ours), and the
household things are appended after them.

Type channel (``OBJECT_TO_IDX``)::

     0 unseen      6 ball        12 book      18 tv             24 bed
     1 empty       7 box         13 cup       19 light          25 wardrobe
     2 wall        8 goal        14 bowl      20 trash_bin      26 washer
     3 floor       9 lava        15 shirt     21 refrigerator   27 toilet
     4 door       10 agent       16 sofa      22 coffeemaker
     5 key        11 pen         17 table     23 dishwasher

Colour channel (``COLOR_TO_IDX``, minigrid's): 0 red, 1 green, 2 blue, 3 purple, 4 yellow,
5 grey. Objects use the first five; walls, furniture and appliances are grey; doors take any.

State channel (``STATE_TO_IDX``): 0 open, 1 closed (doors; 2 locked is minigrid's and never
produced here, doors are never locked), 3 off, 4 on (lights and TVs). Appliance states have
values of their own so that a state index means the same thing whatever the type; every
other cell has state 0.

``N_TYPES``, ``N_COLORS`` and ``N_STATES`` are one more than the largest value of each
channel: the sizes of embedding tables over the channels.
"""

from __future__ import annotations

# minigrid.core.constants, copied rather than imported: importing it loads all of minigrid
# and pygame (~0.4 s), which the learner and the model never need. tests/test_env_encoding.py
# checks that the copy equals minigrid's tables.
_MINIGRID_OBJECTS = {
    "unseen": 0, "empty": 1, "wall": 2, "floor": 3, "door": 4, "key": 5, "ball": 6, "box": 7,
    "goal": 8, "lava": 9, "agent": 10,
}
_MINIGRID_COLORS = {"red": 0, "green": 1, "blue": 2, "purple": 3, "yellow": 4, "grey": 5}
_MINIGRID_STATES = {"open": 0, "closed": 1, "locked": 2}

OBJECT_TYPES: tuple[str, ...] = ("pen", "book", "cup", "bowl", "shirt")
"""Things the agent can pick up."""

APPLIANCE_TYPES: tuple[str, ...] = ("tv", "light")
"""Furniture with an on/off state that `toggle` switches."""

FURNITURE_TYPES: tuple[str, ...] = (
    "sofa", "table", "tv", "light", "trash_bin", "refrigerator", "coffeemaker",
    "dishwasher", "bed", "wardrobe", "washer", "toilet",
)
"""Everything that stands in a room and blocks movement (appliances included)."""

ROOM_TYPES: tuple[str, ...] = ("living_room", "kitchen", "bedroom", "bathroom")

ROOM_FURNITURE: dict[str, tuple[str, ...]] = {
    "living_room": ("sofa", "table", "tv", "light", "trash_bin"),
    "kitchen": ("refrigerator", "coffeemaker", "dishwasher", "table", "light", "trash_bin"),
    "bedroom": ("bed", "table", "wardrobe", "tv", "light", "trash_bin"),
    "bathroom": ("washer", "toilet", "light", "trash_bin"),
}
"""Paper table 1: each room holds exactly one of each item of its row."""

OBJECT_COLORS: tuple[str, ...] = ("red", "green", "blue", "yellow", "purple")
"""Colours an object can have (paper table 1)."""

FURNITURE_COLOR = "grey"

_HOUSEHOLD_TYPES = (
    "pen", "book", "cup", "bowl", "shirt", "sofa", "table", "tv", "light", "trash_bin",
    "refrigerator", "coffeemaker", "dishwasher", "bed", "wardrobe", "washer", "toilet",
)

OBJECT_TO_IDX: dict[str, int] = dict(_MINIGRID_OBJECTS)
for _name in _HOUSEHOLD_TYPES:
    OBJECT_TO_IDX[_name] = len(OBJECT_TO_IDX)
del _name

COLOR_TO_IDX: dict[str, int] = dict(_MINIGRID_COLORS)

STATE_TO_IDX: dict[str, int] = {**_MINIGRID_STATES, "off": 3, "on": 4}

N_TYPES = max(OBJECT_TO_IDX.values()) + 1
N_COLORS = max(COLOR_TO_IDX.values()) + 1
N_STATES = max(STATE_TO_IDX.values()) + 1
