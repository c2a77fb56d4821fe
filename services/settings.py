"""Every service's settings from dataclass defaults, a TOML file and command-line options.

The tables of a config file are the services' own (`[up]`, `[learner]`, `[worker]`,
`[teacher]`, `[eval]`) and the sections they share (`[model]`, `[a2c]`, `[ppo]`, `[zenoh]`,
`[curriculum]`, `[env]`), each filling the nested field of its name in every service that has one
(`common.runtime.config.assemble`). `tscl` commands, `tscl experiment` and `tscl sweep` all build
their configs here, so a value is checked the same way wherever it comes from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.rl import algorithms
from common.runtime.config import ConfigError, assemble, known_tables, load_toml, overrides
from services.evaluator import EvalConfig
from services.learner import LearnerConfig
from services.teacher import TeacherConfig
from services.up import UpConfig, check_tables
from services.worker import WorkerConfig

SERVICES = {"up": UpConfig, "learner": LearnerConfig, "worker": WorkerConfig, "teacher": TeacherConfig, "eval": EvalConfig}
TABLES = known_tables(SERVICES)
"""up, learner, worker, teacher, eval, and the shared zenoh, model, a2c, ppo, env, curriculum."""
MANUAL_OPTIONS = ("trajectory", "pacing", "ordering", "advance_at", "advance_window")


def configs(path: str | Path | None, names: tuple[str, ...], **cli: dict[str, Any]) -> dict[str, Any]:
    """The configs of the services `names`, from the file at `path` with the CLI's options on top
    ({table: {option: value or None}}; None is an option not given)."""
    given = {table: overrides(**values) for table, values in cli.items()}
    data = load_toml(path)
    built = assemble({n: SERVICES[n] for n in names}, data, given, TABLES, f"config file {str(path)!r}")
    if "learner" in built:
        algo = built["learner"].algo
        unused = next((t for t in algorithms.NAMES if t != algo and t in data), None)
        if unused:
            raise ConfigError(f"[{unused}] sets {unused.upper()}'s settings, and [learner] algo is "
                              f"{algo!r}: they would go unused (set algo = {unused!r}, or leave [{unused}] out)")
    return built


def curriculum_table(data: dict[str, Any]) -> dict | None:
    """A config file's curriculum settings: its [curriculum] table, else [teacher] curriculum; None if neither."""
    if "curriculum" in data:
        return data["curriculum"]
    teacher = data.get("teacher")
    return teacher.get("curriculum") if isinstance(teacher, dict) else None


def teacher_runs(path: str | Path | None, curriculum: str | None) -> bool:
    """Whether `tscl up` starts a teacher: --curriculum, a [curriculum] table or [teacher] curriculum
    says so. A [teacher] table without any of them would go unused: ConfigError."""
    data = load_toml(path)
    teacher = data.get("teacher", {})
    runs = curriculum is not None or curriculum_table(data) is not None
    if teacher and not runs:
        raise ConfigError("[teacher] sets the teacher's settings, and no teacher runs: give --curriculum, "
                          "or a [curriculum] table")
    return runs


def check_config(path: str | Path | None) -> None:
    """Build every service's config from the file, as the runs a tool starts will, and refuse what
    `tscl up` would replace: a bad value fails at once, not when a run that uses it starts."""
    configs(path, tuple(SERVICES))
    check_tables(load_toml(path))


def check_curriculum_options(cur: dict[str, Any], name: str | None, path: str | Path | None = None) -> None:
    """Options for a curriculum that will not run would be silently unused: refuse them, given on the
    command line (`cur`) or in the config file's curriculum table. `name` is the curriculum that runs
    (None: no teacher)."""
    given = [f"--{k.replace('_', '-')}" for k, v in cur.items() if k not in ("name", "seed") and v is not None]
    if given and name is None:
        raise ValueError(f"{', '.join(given)} {'needs' if len(given) == 1 else 'need'} a teacher: give --curriculum "
                         "(or a [curriculum] table)")
    table = curriculum_table(load_toml(path))
    manual = [g for g in given if g[2:] in MANUAL_OPTIONS] + [
        f"[curriculum] {k}" for k in (table if isinstance(table, dict) else ()) if k in MANUAL_OPTIONS]
    if manual and name != "manual":
        raise ValueError(f"{', '.join(manual)} {'sets' if len(manual) == 1 else 'set'} the manual curriculum's schedule; "
                         f"the curriculum is {name} (give --curriculum manual)")
