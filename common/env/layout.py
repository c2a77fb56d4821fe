"""The house's layout: rooms as rectangles grown as a tree, each attached to a side of an earlier
one with a door in the shared wall, and the filling of cells that keeps every free cell reachable."""

from __future__ import annotations

import random
from dataclasses import dataclass

from common.env.encoding import ROOM_TYPES

MAX_GEN_TRIES = 20
"""Attempts at attaching a room, and at generating a house, before giving up."""
PROBES = 32
"""Random cells a fill tries before it scans every cell."""

@dataclass(frozen=True)
class Room:
    """A rectangle of cells, walls included: top-left (x, y), width w, height h."""

    type: str
    x: int
    y: int
    w: int
    h: int

    def interior(self) -> list[tuple[int, int]]:
        return [(i, j) for j in range(self.y + 1, self.y + self.h - 1)
                for i in range(self.x + 1, self.x + self.w - 1)]

    def contains(self, i: int, j: int) -> bool:
        return self.x < i < self.x + self.w - 1 and self.y < j < self.y + self.h - 1


def _clash(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    """Two rooms may share wall cells only: their rectangles overlap in a 2x2 block otherwise."""
    iw = min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0])
    ih = min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1])
    return iw >= 2 and ih >= 2


def _attach(rng: random.Random, p: tuple[int, int, int, int], side: int, w: int, h: int):
    """A w x h rectangle sharing side `side` (0 right, 1 bottom, 2 left, 3 top) of p, placed
    so that the two interiors face each other over at least one cell; and a door there."""
    px, py, pw, ph = p
    if side in (0, 2):
        x = px + pw - 1 if side == 0 else px - w + 1
        y = rng.randint(py + 3 - h, py + ph - 3)
        door = (px + pw - 1 if side == 0 else px,
                rng.randint(max(py, y) + 1, min(py + ph, y + h) - 2))
    else:
        y = py + ph - 1 if side == 1 else py - h + 1
        x = rng.randint(px + 3 - w, px + pw - 3)
        door = (rng.randint(max(px, x) + 1, min(px + pw, x + w) - 2),
                py + ph - 1 if side == 1 else py)
    return (x, y, w, h), door


def generate_layout(rng: random.Random, n_rooms: int, min_size: int, max_size: int):
    """Rooms (shifted so the top-left is (0, 0)) and door cells. Bounded: after
    MAX_GEN_TRIES random attachments a room goes to the right of the rightmost room,
    where nothing can clash."""
    rects = [(0, 0, rng.randint(min_size, max_size), rng.randint(min_size, max_size))]
    doors = []
    for _ in range(n_rooms - 1):
        w, h = rng.randint(min_size, max_size), rng.randint(min_size, max_size)
        for _ in range(MAX_GEN_TRIES):
            rect, door = _attach(rng, rng.choice(rects), rng.randrange(4), w, h)
            if not any(_clash(rect, r) for r in rects):
                break
        else:
            rightmost = max(rects, key=lambda r: r[0] + r[2])
            rect, door = _attach(rng, rightmost, 0, w, h)
        rects.append(rect)
        doors.append(door)
    x0 = min(r[0] for r in rects)
    y0 = min(r[1] for r in rects)
    types = rng.sample(ROOM_TYPES, n_rooms)
    rooms = [Room(t, x - x0, y - y0, w, h) for t, (x, y, w, h) in zip(types, rects)]
    return rooms, [(x - x0, y - y0) for x, y in doors]


# 3x3 ring around a cell, in cyclic order; even indices are the 4-neighbours
_RING = ((0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1))
_SIDES = ((0, -1), (1, 0), (0, 1), (-1, 0))


class Filler:
    """Fills cells one at a time without ever cutting the free space in two.

    `free` marks cells the agent can stand on (floor and doors). Blocking cell p keeps the
    free cells connected if p's free 4-neighbours are connected through its 8 neighbours
    (a local test that implies the global property); `reachable` cells (objects,
    appliances) must also keep at least one free side."""

    def __init__(self, width: int, height: int):
        self.width = width
        self.free = bytearray(width * height)
        self.reachable: set[int] = set()  # cell indices j * width + i

    def can_fill(self, i: int, j: int, needs_side: bool) -> bool:
        f, w = self.free, self.width
        k = j * w + i
        ring = (f[k - w], f[k - w + 1], f[k + 1], f[k + w + 1],
                f[k + w], f[k + w - 1], f[k - 1], f[k - w - 1])
        if needs_side and not (ring[0] or ring[2] or ring[4] or ring[6]):
            return False
        if 0 in ring:
            start = ring.index(0)
            runs_with_side, in_run, side = 0, False, False
            for n in range(start + 1, start + 9):
                if ring[n % 8]:
                    if not in_run:
                        in_run, side = True, False
                    side = side or n % 2 == 0
                elif in_run:
                    in_run = False
                    runs_with_side += side
            if runs_with_side > 1:
                return False
        for d in (-w, 1, w, -1):
            q = k + d
            if q in self.reachable and not any(f[q + e] and q + e != k for e in (-w, 1, w, -1)):
                return False
        return True

    def fill(self, rng: random.Random, cells: list[tuple[int, int]],
             needs_side: bool) -> tuple[int, int] | None:
        """Block a random cell of `cells` that can be filled: random probes first (cheaper
        than shuffling), then a scan of all of them so that None means none fits."""
        n = len(cells)
        for _ in range(PROBES):
            i, j = cells[int(rng.random() * n)]  # randrange is ~10x slower
            if self.free[j * self.width + i] and self.can_fill(i, j, needs_side):
                return self._take(i, j, needs_side)
        for i, j in cells:
            if self.free[j * self.width + i] and self.can_fill(i, j, needs_side):
                return self._take(i, j, needs_side)
        return None

    def _take(self, i: int, j: int, needs_side: bool) -> tuple[int, int]:
        self.free[j * self.width + i] = 0
        if needs_side:
            self.reachable.add(j * self.width + i)
        return i, j
