"""The household MiniGrid environment (paper section 2.1).

Layout. Rooms are rectangles whose width and height are drawn from the spatial level's
range (6..9 by default) **walls included**, so a 6x6 room has 4x4 free cells inside. Rooms
grow as a tree: each new room is attached to a random side of a random earlier room,
sharing that wall, with one door in the shared wall, so every room is reachable from every
other. Cells outside all rooms are wall. Doors start open or closed at random, never locked.

Contents. Each room holds exactly one of each item of its row of paper table 1
(``encoding.ROOM_FURNITURE``); there are ``rooms + 1`` objects anywhere in the house, and
the agent starts on a random free cell facing a random way. Furniture and objects block
movement but not sight. A cell is only filled if the free cells around it stay connected
within its 3x3 neighbourhood and every object or appliance keeps a free side, which keeps
every free cell of the house connected: every object and appliance can be reached (closed
doors are opened by ``toggle``).

Episode. ``max_steps = 3 * interior_cells``, the number of cells inside the walls of all
rooms summed (48 for one 6x6 room, 588 for four 9x9 rooms), unless given. Success: picking
up the named object (fetch) or toggling the named appliance on (switch), reward
``1 - 0.9 * steps / max_steps``. Picking up any other object or switching on any other
appliance ends the episode with reward 0; so does running out of steps (truncation).

Observation. minigrid's 7x7 egocentric view with minigrid's occlusion rule, computed from
a numpy copy of the encoded grid instead of minigrid's per-cell Python objects (the copy is
updated on every change, so both always agree; a test checks them against minigrid's own
``gen_obs``). Codes are those of ``common.env.encoding``.
"""

from __future__ import annotations

import random
from enum import IntEnum
from typing import Any

import numpy as np
from gymnasium import spaces
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Door, Wall, WorldObj
from minigrid.minigrid_env import MiniGridEnv

from common.env.encoding import (
    APPLIANCE_TYPES,
    COLOR_TO_IDX,
    OBJECT_COLORS,
    OBJECT_TO_IDX,
    ROOM_FURNITURE,
)
from common.env.layout import MAX_GEN_TRIES, Filler, Room, generate_layout
from common.env.missions import sample_mission
from common.env.subtasks import DEFAULT_GRID, SubtaskGrid
from common.env.things import OFF, ON, Appliance, Furniture, HouseholdObject

VIEW = 7
_PAD = VIEW - 1  # the encoded grid is padded with walls so a view slice never leaves it
_WALL_CODE = (OBJECT_TO_IDX["wall"], COLOR_TO_IDX["grey"], 0)
_EMPTY_CODE = (OBJECT_TO_IDX["empty"], 0, 0)
_DOOR, _WALL = OBJECT_TO_IDX["door"], OBJECT_TO_IDX["wall"]
_DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))  # minigrid's DIR_TO_VEC: right, down, left, up
# np.rot90(view, (d + 1) % 4, axes=(1, 0)) for agent direction d, as views
_ROTATIONS = (
    lambda m: m[::-1].swapaxes(0, 1),
    lambda m: m[::-1, ::-1],
    lambda m: m.swapaxes(0, 1)[::-1],
    lambda m: m,
)


class Actions(IntEnum):
    turn_left = 0
    turn_right = 1
    move_forward = 2
    toggle = 3
    pickup = 4




# --------------------------------------------------------------------------------------
# The environment
# --------------------------------------------------------------------------------------


def _placeholder_mission() -> str:
    return "get the red cup"


class HouseholdEnv(MiniGridEnv):
    """Household MiniGrid: fetch an object or switch on an appliance (see module docstring).

    subtask: a subtask id of `grid` (default the target, M3S3); can be changed per episode
      with ``reset(options={"subtask": id})``.
    max_steps: fixed episode limit; None means ``3 * interior_cells`` of each layout.
    grid: the SubtaskGrid (default common.env.subtasks.DEFAULT_GRID).
    """

    # rgb_array only: "human" would open a pygame window, which nothing here needs
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, subtask: str = "M3S3", max_steps: int | None = None,
                 grid: SubtaskGrid | None = None, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        super().__init__(mission_space=MissionSpace(_placeholder_mission), width=9, height=9,
                         max_steps=1, render_mode=render_mode)
        if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
        self.subtask_grid = grid or DEFAULT_GRID
        self.subtask = self.subtask_grid.get(subtask)
        self.fixed_max_steps = max_steps
        self.actions = Actions
        self.action_space = spaces.Discrete(len(Actions))
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (VIEW, VIEW, 3), np.uint8),
            "direction": spaces.Discrete(4),
            "mission": spaces.Text(max_length=96, charset="abcdefghijklmnopqrstuvwxyz "),
        })
        self.reward_range = (0, 1)

    # ---- episode generation ----------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super(MiniGridEnv, self).reset(seed=seed)
        if options and "subtask" in options:
            self.subtask = self.subtask_grid.get(options["subtask"])
        # one draw from np_random seeds a Python RNG: generation makes ~100 small draws,
        # each ~10x cheaper from random.Random than from a numpy Generator
        rng = random.Random(int(self.np_random.integers(2**63)))
        for _ in range(MAX_GEN_TRIES):
            info = self._generate(rng)
            if info is not None:
                break
        else:
            raise RuntimeError(f"could not fill a layout for {self.subtask.id} in "
                               f"{MAX_GEN_TRIES} tries; rooms too small for their contents?")
        self.carrying = None
        self.step_count = 0
        return self.gen_obs(), info

    def _generate(self, rng: random.Random) -> dict[str, Any] | None:
        sp = self.subtask.spatial
        rooms, doors = generate_layout(rng, rng.randint(sp.min_rooms, sp.max_rooms),
                                       sp.min_size, sp.max_size)
        width = max(r.x + r.w for r in rooms)
        height = max(r.y + r.h for r in rooms)
        wall = Wall()
        cells: list[WorldObj | None] = [wall] * (width * height)
        filler = Filler(width, height)
        interiors = [r.interior() for r in rooms]
        for interior in interiors:
            for i, j in interior:
                cells[j * width + i] = None
                filler.free[j * width + i] = 1
        door_objs = []
        for i, j in doors:
            door = Door(rng.choice(OBJECT_COLORS), is_open=rng.random() < 0.5)
            cells[j * width + i] = door
            door_objs.append((door, None, (i, j)))
            filler.free[j * width + i] = 1

        furniture, appliances = [], []
        for room, interior in zip(rooms, interiors):
            for kind in ROOM_FURNITURE[room.type]:
                is_appliance = kind in APPLIANCE_TYPES
                pos = filler.fill(rng, interior, needs_side=is_appliance)
                if pos is None:
                    return None
                obj = Appliance(kind) if is_appliance else Furniture(kind)
                cells[pos[1] * width + pos[0]] = obj
                (appliances if is_appliance else furniture).append((obj, room, pos))

        everywhere = [c for interior in interiors for c in interior]
        spots = [filler.fill(rng, everywhere, needs_side=True) for _ in range(len(rooms) + 1)]
        free_left = [c for c in everywhere if filler.free[c[1] * width + c[0]]]
        if None in spots or not free_left:
            return None
        spot_rooms = [next(r for r in rooms if r.contains(*p)) for p in spots]
        mission = sample_mission(rng, self.subtask.mission, [r.type for r in spot_rooms],
                                 [(a.type, r.type) for a, r, _ in appliances])
        objects = []
        for (kind, color), room, pos in zip(mission.objects, spot_rooms, spots):
            obj = HouseholdObject(kind, color)
            cells[pos[1] * width + pos[0]] = obj
            objects.append((obj, room, pos))

        self.width, self.height = width, height
        self.grid = Grid(width, height)
        self.grid.grid = cells
        placed = door_objs + furniture + appliances + objects
        for obj, _, pos in placed:
            obj.init_pos = obj.cur_pos = pos
        self.agent_pos = rng.choice(free_left)
        self.agent_dir = rng.randrange(4)
        self.rooms = rooms
        self.mission = mission.text
        self.mission_kind = mission.kind
        targets = objects if mission.kind == "fetch" else appliances
        self.target, target_room, target_pos = targets[mission.target]
        interior_cells = sum((r.w - 2) * (r.h - 2) for r in rooms)
        self.max_steps = self.fixed_max_steps or 3 * interior_cells
        self._encode_all(placed)
        return self._describe(mission, (target_room, target_pos), objects, appliances,
                              furniture, door_objs)

    def _describe(self, mission, target_at, objects, appliances, furniture, doors) -> dict[str, Any]:
        """The reset info: a plain, JSON-able description of the episode."""
        target_room, target_pos = target_at
        return {
            "subtask": self.subtask.id,
            "mission": mission.text,
            "mission_kind": mission.kind,
            "template": mission.template,
            "target": {"type": self.target.type,
                       "color": self.target.color if mission.kind == "fetch" else None,
                       "room": target_room.type, "pos": list(target_pos)},
            "rooms": [{"type": r.type, "top_left": [r.x, r.y], "width": r.w, "height": r.h}
                      for r in self.rooms],
            "objects": [{"type": o.type, "color": o.color, "room": r.type, "pos": list(p)}
                        for o, r, p in objects],
            "appliances": [{"type": o.type, "room": r.type, "pos": list(p)}
                           for o, r, p in appliances],
            "furniture": [{"type": o.type, "room": r.type, "pos": list(p)}
                          for o, r, p in furniture],
            "doors": [{"pos": list(p), "open": d.is_open} for d, _, p in doors],
            "agent": {"pos": list(self.agent_pos), "dir": self.agent_dir},
            "max_steps": self.max_steps,
        }

    def _encode_all(self, placed: list[tuple[WorldObj, Room | None, tuple[int, int]]]) -> None:
        """The encoded grid and its opacity (walls and closed doors block sight), padded."""
        enc = np.empty((self.width + 2 * _PAD, self.height + 2 * _PAD, 3), np.uint8)
        enc[:] = _WALL_CODE
        for r in self.rooms:
            enc[_PAD + r.x + 1:_PAD + r.x + r.w - 1, _PAD + r.y + 1:_PAD + r.y + r.h - 1] = _EMPTY_CODE
        xs = [_PAD + p[0] for _, _, p in placed]
        ys = [_PAD + p[1] for _, _, p in placed]
        enc[xs, ys] = [obj.encode() for obj, _, _ in placed]
        self._enc = enc
        self._opaque = (enc[:, :, 0] == _WALL) | ((enc[:, :, 0] == _DOOR) & (enc[:, :, 2] != 0))

    # ---- dynamics --------------------------------------------------------------------

    def step(self, action):
        self.step_count += 1
        reward, terminated, outcome = 0.0, False, None
        ax, ay = self.agent_pos
        dx, dy = _DIRS[self.agent_dir]
        fx, fy = ax + dx, ay + dy
        cell = self.grid.grid[fy * self.width + fx]  # the agent never stands on the border

        if action == Actions.turn_left:
            self.agent_dir = (self.agent_dir - 1) % 4
        elif action == Actions.turn_right:
            self.agent_dir = (self.agent_dir + 1) % 4
        elif action == Actions.move_forward:
            if cell is None or cell.can_overlap():
                self.agent_pos = (fx, fy)
        elif action == Actions.toggle:
            if isinstance(cell, Door):
                cell.toggle(self, (fx, fy))
                self._enc[_PAD + fx, _PAD + fy, 2] = 0 if cell.is_open else 1
                self._opaque[_PAD + fx, _PAD + fy] = not cell.is_open
            elif isinstance(cell, Appliance):
                cell.toggle(self, (fx, fy))
                self._enc[_PAD + fx, _PAD + fy, 2] = ON if cell.is_on else OFF
                if cell.is_on:
                    terminated = True
                    outcome = "success" if cell is self.target else "wrong_appliance"
        elif action == Actions.pickup:
            if isinstance(cell, HouseholdObject):
                self.carrying = cell
                cell.cur_pos = (-1, -1)
                self.grid.grid[fy * self.width + fx] = None
                self._enc[_PAD + fx, _PAD + fy] = _EMPTY_CODE
                terminated = True
                outcome = "success" if cell is self.target else "wrong_object"
        else:
            raise ValueError(f"unknown action {action!r}; allowed: 0..{len(Actions) - 1}")

        if outcome == "success":
            reward = self._reward()
        truncated = not terminated and self.step_count >= self.max_steps
        if truncated:
            outcome = "timeout"
        info = {} if outcome is None else {"success": outcome == "success", "outcome": outcome}
        return self.gen_obs(), reward, terminated, truncated, info

    # ---- observation -----------------------------------------------------------------

    def gen_obs(self) -> dict[str, Any]:
        """minigrid's gen_obs, on the encoded grid (see module docstring)."""
        ax, ay = self.agent_pos
        d = self.agent_dir
        # top-left of the view in world coordinates (minigrid's get_view_exts)
        tx = (ax, ax - 3, ax - 6, ax - 3)[d]
        ty = (ay - 3, ay, ay - 3, ay - 6)[d]
        x, y = _PAD + tx, _PAD + ty
        # rotate so that the agent looks up from the bottom-middle cell (minigrid's
        # rotate_left, d + 1 times); slicing is ~8x faster than np.rot90
        rotate = _ROTATIONS[d]
        image = rotate(self._enc[x:x + VIEW, y:y + VIEW]).copy()
        opaque = rotate(self._opaque[x:x + VIEW, y:y + VIEW]).tobytes()
        np.multiply(image, _visible(opaque), out=image)
        image[VIEW // 2, VIEW - 1] = self.carrying.encode() if self.carrying else _EMPTY_CODE
        return {"image": image, "direction": d, "mission": self.mission}

    # ---- text view -------------------------------------------------------------------

    def ascii_map(self) -> str:
        """Two characters per cell; see ASCII_LEGEND."""
        lines = []
        for j in range(self.height):
            row = []
            for i in range(self.width):
                if (i, j) == tuple(self.agent_pos):
                    row.append(2 * ">v<^"[self.agent_dir])
                else:
                    row.append(_ascii_cell(self.grid.grid[j * self.width + i]))
            lines.append("".join(row))
        return "\n".join(lines)


# --------------------------------------------------------------------------------------
# Visibility (minigrid's Grid.process_vis), memoised on the pattern of opaque cells
# --------------------------------------------------------------------------------------

_VIS_CACHE: dict[bytes, np.ndarray] = {}  # opaque pattern -> (7, 7, 1) uint8 0/1 mask
_VIS_CACHE_MAX = 1 << 16


def _visible(opaque: bytes) -> np.ndarray:
    mask = _VIS_CACHE.get(opaque)
    if mask is None:
        if len(_VIS_CACHE) >= _VIS_CACHE_MAX:
            _VIS_CACHE.clear()
        mask = _VIS_CACHE[opaque] = _process_vis(opaque)
    return mask


def _process_vis(opaque: bytes) -> np.ndarray:
    """Same propagation as minigrid's Grid.process_vis; cell (i, j) is opaque[i * VIEW + j]."""
    n = VIEW
    mask = [[False] * n for _ in range(n)]  # mask[i][j]
    mask[n // 2][n - 1] = True
    for j in reversed(range(n)):
        for i in range(n - 1):
            if mask[i][j] and not opaque[i * n + j]:
                mask[i + 1][j] = True
                if j > 0:
                    mask[i + 1][j - 1] = mask[i][j - 1] = True
        for i in reversed(range(1, n)):
            if mask[i][j] and not opaque[i * n + j]:
                mask[i - 1][j] = True
                if j > 0:
                    mask[i - 1][j - 1] = mask[i][j - 1] = True
    return np.array(mask, dtype=np.uint8)[:, :, None]


# --------------------------------------------------------------------------------------
# ASCII maps
# --------------------------------------------------------------------------------------

_ASCII_OBJECT = {"pen": "p", "book": "b", "cup": "c", "bowl": "w", "shirt": "s"}
_ASCII_FURNITURE = {
    "sofa": "SO", "table": "TA", "tv": "Tv", "light": "Li", "trash_bin": "TB",
    "refrigerator": "RF", "coffeemaker": "CM", "dishwasher": "DW", "bed": "BE",
    "wardrobe": "WR", "washer": "WA", "toilet": "TO",
}
ASCII_LEGEND = (
    "## wall   D_ closed door   __ open door   >> v< agent (facing)\n"
    "objects: type p pen, b book, c cup, w bowl, s shirt + colour R G B Y P (e.g. cP)\n"
    "furniture: SO sofa, TA table, Tv tv, Li light (T* / L* when on), TB trash bin,\n"
    "  RF refrigerator, CM coffeemaker, DW dishwasher, BE bed, WR wardrobe, WA washer, TO toilet"
)


def _ascii_cell(obj: WorldObj | None) -> str:
    if obj is None:
        return "  "
    if obj.type == "wall":
        return "##"
    if isinstance(obj, Door):
        return "__" if obj.is_open else "D_"
    if isinstance(obj, HouseholdObject):
        return _ASCII_OBJECT[obj.type] + obj.color[0].upper()
    code = _ASCII_FURNITURE[obj.type]
    return code[0] + "*" if isinstance(obj, Appliance) and obj.is_on else code


