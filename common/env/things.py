"""The household's things: objects (picked up), furniture (in the way) and appliances (switched on
and off), as minigrid world objects with this project's codes (`common.env.encoding`), and how
each is drawn in a rendered frame."""

from __future__ import annotations

import numpy as np
from minigrid.core.constants import COLORS
from minigrid.core.world_object import WorldObj
from minigrid.minigrid_env import MiniGridEnv
from minigrid.utils.rendering import (
    fill_coords,
    point_in_circle,
    point_in_line,
    point_in_rect,
    point_in_triangle,
)

from common.env.encoding import COLOR_TO_IDX, FURNITURE_COLOR, OBJECT_TO_IDX, STATE_TO_IDX

OFF, ON = STATE_TO_IDX["off"], STATE_TO_IDX["on"]



class HouseholdThing(WorldObj):
    """Base of the new object types. WorldObj.__init__ is bypassed: it only accepts
    minigrid's own type names, and we do not add ours to minigrid's global table."""

    def __init__(self, type: str, color: str):
        self.type = type
        self.color = color
        self.contains = None
        self.init_pos = None
        self.cur_pos = None

    def encode(self) -> tuple[int, int, int]:
        return (OBJECT_TO_IDX[self.type], COLOR_TO_IDX[self.color], 0)

    def render(self, img: np.ndarray) -> None:
        _DRAW[self.type](img, self)


class HouseholdObject(HouseholdThing):
    """pen, book, cup, bowl, shirt: picked up by `pickup`."""

    def can_pickup(self) -> bool:
        return True


class Furniture(HouseholdThing):
    def __init__(self, type: str):
        super().__init__(type, FURNITURE_COLOR)


class Appliance(Furniture):
    """A light or a TV: `toggle` switches it on and off."""

    def __init__(self, type: str):
        super().__init__(type)
        self.is_on = False

    def toggle(self, env: MiniGridEnv, pos: tuple[int, int]) -> bool:
        self.is_on = not self.is_on
        return True

    def encode(self) -> tuple[int, int, int]:
        return (OBJECT_TO_IDX[self.type], COLOR_TO_IDX[self.color], ON if self.is_on else OFF)


_WOOD, _DARK_WOOD = (190, 140, 80), (110, 70, 35)
_WHITE, _DARK = (230, 230, 230), (40, 40, 40)


def _c(obj: WorldObj) -> tuple[int, int, int]:
    return tuple(int(v) for v in COLORS[obj.color])


def _draw_pen(img, o):
    fill_coords(img, point_in_line(0.2, 0.8, 0.75, 0.25, r=0.06), _c(o))
    fill_coords(img, point_in_circle(0.8, 0.2, 0.06), _WHITE)


def _draw_book(img, o):
    fill_coords(img, point_in_rect(0.2, 0.8, 0.15, 0.85), _c(o))
    fill_coords(img, point_in_rect(0.2, 0.32, 0.15, 0.85), tuple(v // 2 for v in _c(o)))
    fill_coords(img, point_in_rect(0.72, 0.78, 0.2, 0.8), _WHITE)


def _draw_cup(img, o):
    fill_coords(img, point_in_circle(0.68, 0.55, 0.16), _c(o))
    fill_coords(img, point_in_circle(0.68, 0.55, 0.08), (0, 0, 0))
    fill_coords(img, point_in_rect(0.25, 0.65, 0.3, 0.8), _c(o))


def _draw_bowl(img, o):
    disk = point_in_circle(0.5, 0.4, 0.38)
    fill_coords(img, lambda x, y: y >= 0.4 and disk(x, y), _c(o))


def _draw_shirt(img, o):
    fill_coords(img, point_in_rect(0.3, 0.7, 0.25, 0.85), _c(o))
    fill_coords(img, point_in_rect(0.12, 0.88, 0.25, 0.45), _c(o))
    fill_coords(img, point_in_triangle((0.4, 0.25), (0.6, 0.25), (0.5, 0.38)), (0, 0, 0))


def _draw_sofa(img, o):
    fill_coords(img, point_in_rect(0.05, 0.95, 0.2, 0.5), (120, 60, 50))
    fill_coords(img, point_in_rect(0.05, 0.95, 0.45, 0.8), (160, 80, 65))
    fill_coords(img, point_in_rect(0.05, 0.2, 0.35, 0.85), (120, 60, 50))
    fill_coords(img, point_in_rect(0.8, 0.95, 0.35, 0.85), (120, 60, 50))


def _draw_table(img, o):
    fill_coords(img, point_in_rect(0.1, 0.9, 0.25, 0.4), _WOOD)
    fill_coords(img, point_in_rect(0.15, 0.25, 0.4, 0.85), _WOOD)
    fill_coords(img, point_in_rect(0.75, 0.85, 0.4, 0.85), _WOOD)


def _draw_tv(img, o):
    fill_coords(img, point_in_rect(0.08, 0.92, 0.15, 0.7), (20, 20, 20))
    fill_coords(img, point_in_rect(0.14, 0.86, 0.21, 0.64), (120, 200, 255) if o.is_on else (60, 60, 70))
    fill_coords(img, point_in_rect(0.4, 0.6, 0.7, 0.85), (20, 20, 20))


def _draw_light(img, o):
    if o.is_on:
        fill_coords(img, point_in_circle(0.5, 0.3, 0.45), (90, 90, 30))
    shade = (255, 240, 80) if o.is_on else (150, 150, 120)
    fill_coords(img, point_in_triangle((0.5, 0.1), (0.2, 0.45), (0.8, 0.45)), shade)
    fill_coords(img, point_in_rect(0.47, 0.53, 0.45, 0.85), (150, 150, 150))
    fill_coords(img, point_in_rect(0.3, 0.7, 0.85, 0.92), (150, 150, 150))


def _draw_trash_bin(img, o):
    fill_coords(img, point_in_rect(0.25, 0.75, 0.3, 0.9), (110, 130, 110))
    fill_coords(img, point_in_rect(0.2, 0.8, 0.2, 0.3), (80, 100, 80))


def _draw_refrigerator(img, o):
    fill_coords(img, point_in_rect(0.2, 0.8, 0.05, 0.95), _WHITE)
    fill_coords(img, point_in_rect(0.2, 0.8, 0.38, 0.42), (120, 120, 120))
    fill_coords(img, point_in_rect(0.68, 0.73, 0.15, 0.32), (120, 120, 120))
    fill_coords(img, point_in_rect(0.68, 0.73, 0.48, 0.7), (120, 120, 120))


def _draw_coffeemaker(img, o):
    fill_coords(img, point_in_rect(0.25, 0.75, 0.15, 0.85), (60, 40, 30))
    fill_coords(img, point_in_circle(0.5, 0.62, 0.15), (170, 110, 60))


def _draw_dishwasher(img, o):
    fill_coords(img, point_in_rect(0.1, 0.9, 0.1, 0.9), (190, 190, 200))
    fill_coords(img, point_in_rect(0.1, 0.9, 0.1, 0.25), (90, 90, 100))
    fill_coords(img, point_in_rect(0.3, 0.7, 0.32, 0.37), (60, 60, 60))


def _draw_bed(img, o):
    fill_coords(img, point_in_rect(0.1, 0.9, 0.05, 0.95), _DARK_WOOD)
    fill_coords(img, point_in_rect(0.15, 0.85, 0.35, 0.9), (70, 100, 180))
    fill_coords(img, point_in_rect(0.25, 0.75, 0.1, 0.28), _WHITE)


def _draw_wardrobe(img, o):
    fill_coords(img, point_in_rect(0.1, 0.9, 0.05, 0.95), _DARK_WOOD)
    fill_coords(img, point_in_rect(0.48, 0.52, 0.05, 0.95), _DARK)
    fill_coords(img, point_in_circle(0.4, 0.5, 0.04), (220, 200, 120))
    fill_coords(img, point_in_circle(0.6, 0.5, 0.04), (220, 200, 120))


def _draw_washer(img, o):
    fill_coords(img, point_in_rect(0.1, 0.9, 0.1, 0.9), _WHITE)
    fill_coords(img, point_in_rect(0.1, 0.9, 0.1, 0.2), (150, 150, 150))
    fill_coords(img, point_in_circle(0.5, 0.55, 0.28), (70, 70, 80))
    fill_coords(img, point_in_circle(0.5, 0.55, 0.2), (120, 170, 220))


def _draw_toilet(img, o):
    fill_coords(img, point_in_rect(0.3, 0.7, 0.1, 0.35), _WHITE)
    fill_coords(img, point_in_circle(0.5, 0.62, 0.25), _WHITE)
    fill_coords(img, point_in_circle(0.5, 0.62, 0.13), (150, 190, 210))


_DRAW = {
    "pen": _draw_pen, "book": _draw_book, "cup": _draw_cup, "bowl": _draw_bowl,
    "shirt": _draw_shirt, "sofa": _draw_sofa, "table": _draw_table, "tv": _draw_tv,
    "light": _draw_light, "trash_bin": _draw_trash_bin, "refrigerator": _draw_refrigerator,
    "coffeemaker": _draw_coffeemaker, "dishwasher": _draw_dishwasher, "bed": _draw_bed,
    "wardrobe": _draw_wardrobe, "washer": _draw_washer, "toilet": _draw_toilet,
}
