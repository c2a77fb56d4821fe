"""The one place environments are made: the `[env]` table -> a subtask's gymnasium environment.

A subtask of the grid is either a household subtask id (`M2S1`), made as
``gymnasium.make(id, subtask=..., grid=...)`` with the `[env]` id (`tscl/Household-v0`), or a
gymnasium id of its own (`BabyAI-GoToLocal-v0`), made as ``gymnasium.make(subtask)``; both get
the table's `kwargs`. Every process of a run must run the same environments: `record` is what
the learner keeps in its checkpoint and sends with its weights, `check_same` refuses another.
`check_contract` tries each subtask once, at start, against the observation contract of
docs/protocol.md and the model's sizes.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium

from common import ENV_ID
from common.env.subtasks import GridError, SubtaskGrid, grid_or_default


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """The `[env]` table: which environments a run trains and evaluates on."""

    id: str = ENV_ID
    """Gymnasium id made for the grid's household subtasks (M1S1 ...), with `subtask=` and `grid=`."""
    grid_file: str | None = None
    """Subtask grid TOML file (default: common/env/grids/default.toml); its `subtasks` may list
    gymnasium ids, each an environment of its own."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of every environment made (e.g. `max_steps = 64`)."""
    count_bonus: float = 0.0
    """Exploration bonus of the learner's rewards: each step adds count_bonus / sqrt(n), n the agent's
    visits to its cell in the episode (`common.env.bonus`; 0: none). Returns and successes stay the env's."""
    wrong_end_penalty: float = 0.0
    """Penalty of the learner's reward where an episode ends on a wrong object or appliance (another
    environment's failure): that step adds -wrong_end_penalty (`common.env.bonus`; 0: none). Returns and
    successes stay the env's."""
    room_bonus: float = 0.0
    """Exploration bonus of the learner's rewards for leaving the start room: the step on which the agent
    first enters each other room of its episode adds room_bonus (`common.env.bonus`; 0: none). Returns and
    successes stay the env's."""

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValueError(f"env.id must be a gymnasium id, got {self.id!r}")
        if not isinstance(self.kwargs, dict) or not all(isinstance(k, str) and _plain(v) for k, v in self.kwargs.items()):
            raise ValueError(f"env.kwargs must be a table of names to numbers, strings, booleans or lists of them, "
                             f"got {self.kwargs!r}")
        for name in SHAPINGS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ValueError(f"env.{name} must be a finite number >= 0, got {v!r}")
        try:
            grid = grid_or_default(self.grid_file)
        except GridError as exc:
            raise ValueError(f"env.grid_file: {exc}") from None
        object.__setattr__(self, "_grid", grid)  # loaded once; not a field, so not in config.json

    @property
    def grid(self) -> SubtaskGrid:
        return self._grid


SHAPINGS = ("count_bonus", "wrong_end_penalty", "room_bonus")
"""The [env] fields that shape the learner's rewards (common.env.bonus); each is absent from a run's
record when 0, as in the records of runs from before it."""


def _plain(v: Any) -> bool:
    if isinstance(v, list):
        return all(_plain(x) for x in v)
    return isinstance(v, (bool, int, str)) or (isinstance(v, float) and math.isfinite(v))


def make_env(cfg: EnvConfig, subtask: str, **extra: Any):
    """The environment of `subtask` (a subtask id of `cfg.grid`); `extra` goes to gymnasium.make
    (e.g. render_mode). Every finished episode's info has `success` and `outcome`, and with
    `count_bonus` every step's has `bonus` (with `wrong_end_penalty`, a wrong end's step; with
    `room_bonus`, the step into a room first entered)."""
    grid = cfg.grid
    grid.check(subtask)
    if subtask in grid.envs:
        import minigrid  # noqa: F401  (registers the MiniGrid and BabyAI ids)
        from minigrid.envs.babyai.core import roomgrid_level

        # BabyAI's levels print each rejected layout draw (10-20% of resets): normal generation, not
        # news, and it filled the workers' logs. Silenced in that module alone, for every thread.
        roomgrid_level.print = _silent
        env = _Outcome(gymnasium.make(subtask, disable_env_checker=True, **cfg.kwargs, **extra))
    else:
        env = gymnasium.make(cfg.id, disable_env_checker=True, subtask=subtask, grid=grid, **cfg.kwargs, **extra)
    if cfg.count_bonus:
        from common.env.bonus import CountBonus

        env = CountBonus(env, cfg.count_bonus)
    if cfg.wrong_end_penalty:
        from common.env.bonus import WrongEndPenalty

        env = WrongEndPenalty(env, cfg.wrong_end_penalty)
    if cfg.room_bonus:
        from common.env.bonus import RoomBonus

        env = RoomBonus(env, cfg.room_bonus)
    return env


def _silent(*args: Any, **kwargs: Any) -> None:
    pass


class _Outcome(gymnasium.Wrapper):
    """An environment's info made to say how each episode ended, as the household's does: success
    when it terminated with a reward > 0 (minigrid's and BabyAI's rule), else failure or timeout."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and "success" not in info:
            success = bool(terminated and reward > 0)
            info = {**info, "success": success,
                    "outcome": "success" if success else "failure" if terminated else "timeout"}
        return obs, reward, terminated, truncated, info


# ---- what every process of a run agrees on ------------------------------------------------


def record(cfg: EnvConfig) -> dict[str, str]:
    """The environments of a run, as the checkpoint keeps them and the weights carry them: the id,
    the grid's content (a digest: a grid file may sit at another path on another host) and kwargs."""
    grid = json.dumps(asdict(cfg.grid), sort_keys=True, default=list)
    out = {"id": cfg.id, "grid": hashlib.sha256(grid.encode()).hexdigest()[:12],
           "kwargs": json.dumps(cfg.kwargs, sort_keys=True)}
    for name in SHAPINGS:
        if getattr(cfg, name):
            out[name] = repr(float(getattr(cfg, name)))
    return out


_FIELDS = {"id": "env.id", "grid": "env.grid_file", "kwargs": "env.kwargs", **{n: f"env.{n}" for n in SHAPINGS}}


def check_same(ours: dict[str, str], theirs: dict[str, str] | None, whose: str) -> None:
    """ValueError naming the first [env] field in which `theirs` (a record of `whose`: "the learner's
    weights", a checkpoint) differs from ours; None (written before runs kept their env) passes."""
    if theirs is None:
        return
    for key, name in _FIELDS.items():
        if theirs.get(key) != ours.get(key):
            what = "grid content" if key == "grid" else key
            raise ValueError(f"{name}: {whose} are for another environment ({what} {theirs.get(key)!r} there, "
                             f"{ours.get(key)!r} here): give every process of a run the run's [env] table (its config.json)")


# ---- the observation contract (docs/protocol.md) --------------------------------------------


def check_contract(cfg: EnvConfig, model, subtasks: tuple[str, ...] | None = None) -> None:
    """Make each subtask's environment (default: all of the grid's), reset it once and check its
    action count and first observation against the contract and `model` (a ModelConfig):
    ValueError, one line naming the subtask and what does not fit."""
    from common.env import tokenizer

    for s in subtasks or cfg.grid.ids:
        try:
            env = make_env(cfg, s)
        except (gymnasium.error.Error, TypeError) as exc:  # an id gymnasium lacks, kwargs the env does not take
            raise ValueError(f"env: cannot make {s}: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}") from None
        try:
            if not isinstance(env.action_space, gymnasium.spaces.Discrete):
                raise ValueError(f"env: {s} has a {env.action_space} action space; the model needs a discrete one")
            n = int(env.action_space.n)
            if n != model.n_actions:
                raise ValueError(f"env: {s} has {n} actions and model.n_actions is {model.n_actions}: "
                                 f"set [model] n_actions = {n}")
            if cfg.count_bonus and not hasattr(env.unwrapped, "agent_pos"):
                raise ValueError(f"env: {s} has no agent_pos (a minigrid environment's) to count visits by: "
                                 "env.count_bonus needs one (set it to 0)")
            obs, _ = env.reset(seed=0)  # with room_bonus, a ValueError if the env has no rooms
            _check_observation(s, obs, model, tokenizer)
        finally:
            env.close()


def _check_observation(s: str, obs: Any, model, tokenizer) -> None:
    import numpy as np

    if not isinstance(obs, dict) or not {"image", "direction", "mission"} <= set(obs):
        raise ValueError(f"env: {s}'s observation must be a dict of image, direction and mission, got {type(obs).__name__}"
                         + (f" of {', '.join(map(str, obs))}" if isinstance(obs, dict) else ""))
    image = obs["image"]
    if not isinstance(image, np.ndarray) or image.shape != (7, 7, 3) or image.dtype != np.uint8:
        raise ValueError(f"env: {s}'s image must be a uint8 array of shape (7, 7, 3), got "
                         f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}")
    for c, (name, n) in enumerate((("type", model.n_types), ("colour", model.n_colors), ("state", model.n_states))):
        if int(image[..., c].max()) >= n:
            raise ValueError(f"env: {s}'s image has {name} id {int(image[..., c].max())}, beyond the model's {n} "
                             f"(model.n_{'colors' if name == 'colour' else name + 's'})")
    if int(obs["direction"]) not in range(4):
        raise ValueError(f"env: {s}'s direction must be 0..3, got {obs['direction']!r}")
    mission = obs["mission"]
    if not isinstance(mission, str) or not tokenizer.words(mission):
        raise ValueError(f"env: {s}'s mission must be a non-empty text, got {mission!r}")
    unknown = [w for w in tokenizer.words(mission) if w not in tokenizer.VOCAB]
    if unknown:
        raise ValueError(f"env: {s}'s mission {mission!r} has {unknown[0]!r}, not a word of the vocabulary "
                         f"(version {tokenizer.VOCAB_VERSION}, common/env/tokenizer.py)")
    if int(tokenizer.encode(mission).max()) >= model.vocab_size:
        raise ValueError(f"env: {s}'s mission {mission!r} has words beyond the model's vocabulary of "
                         f"{model.vocab_size} (model.vocab_size; this tscl's is {tokenizer.VOCAB_SIZE})")
