"""A sweep file: how every setting is measured ([sweep]), the settings, and the ranking rule.

The sweep file is TOML:

    [sweep]                       # how every setting is measured (SweepConfig fields)
    tasks = ["M1S1:0.5,0.8"]
    seeds = 2
    max_frames = 800_000

    [base.a2c]                    # config tables every setting starts from (tscl up --config)
    lr = 1e-3

    [settings.adam.a2c]           # one setting: tables merged over the base
    optimizer = "adam"

    [settings.adam-fast]          # a setting that extends one above it: its changes, then these
    extends = "adam"
    [settings.adam-fast.a2c]
    lr = 2e-3

    [rank]                        # optional: how the settings are ranked (lab.sweep.ranking)

A setting is known by a hash of its tables, and a run's measurement by a hash of its task and
the [sweep] options (`measure_sha`): a run recorded under either hash is that setting, measured
that way. The torch threads of the learner, workers and evaluator and the evaluator's priority
(`SPEED_ONLY`) are left out of the hash: they change how fast a run trains, not what it learns,
so a run resumed with more threads goes on as the same run.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from lab.bench.time_to_skill import BenchLearnConfig, check_task, parse_task
from lab.sweep import ranking


@dataclass(frozen=True, kw_only=True)
class SweepConfig(BenchLearnConfig):
    """How a sweep measures each setting: bench learn's options, and how runs go on across commands."""

    resumable: bool = False
    """Train each run in its own folder (<out>/runs/<setting>-<subtask>-s<seed>/) with tscl up's
    evaluator, resumed where it stopped by the next command once a time box or a kill cut it."""
    stop_at: float | None = None
    """With resumable: a run ends once the sampled policy's held-out success at an evaluation point
    reaches this (default: the task's highest threshold)."""
    continue_from: str | None = None
    """With resumable: another resumable sweep's --out folder (a path from the directory the sweep
    runs in). A run not started yet goes on from the run of that folder with the same setting, task
    and seed, measured the same way on a smaller budget and finished at it: its files, attempts and
    checkpoint are copied and it trains on to this budget. Runs without one there start afresh, and so
    does a setting whose schedules decay over the budget."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.stop_at is not None and not self.resumable:
            raise ValueError("sweep.stop_at needs sweep.resumable = true (other runs stop once every threshold is passed)")
        if self.continue_from is not None and not self.resumable:
            raise ValueError("sweep.continue_from needs sweep.resumable = true (it continues another sweep's run folders)")
        if self.continue_from is not None and not (Path(self.continue_from) / "runs").is_dir():
            raise ValueError(f"sweep.continue_from must be a resumable sweep's --out folder (with runs/); "
                             f"{self.continue_from!r} has none")
        if self.stop_at is not None and not 0 < self.stop_at <= 1:
            raise ValueError(f"sweep.stop_at must be in (0, 1], got {self.stop_at}")

    def task_tables(self) -> None:
        return None  # each setting's [env]: load_sweep checks every task against every setting's grid

    def stop_for(self, task: str) -> float:
        return self.stop_at if self.stop_at is not None else max(parse_task(task)[1])


SPEED_ONLY = {"learner": ("threads",), "worker": ("threads",), "eval": ("threads", "idle", "nice", "max_behind")}
"""Keys of a setting's tables that are not part of its identity (how fast, not what, it learns)."""


@dataclass(frozen=True)
class Setting:
    name: str
    tables: dict
    """Config tables of this setting (the base merged in)."""

    @property
    def sha(self) -> str:
        identity = {}
        for table, values in self.tables.items():
            speed = SPEED_ONLY.get(table, ())
            kept = {k: v for k, v in values.items() if k not in speed}
            if kept or not values:  # a table of speed keys alone is as if absent
                identity[table] = kept
        return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:12]


def measure_sha(bench: SweepConfig, task: str) -> str:
    """How a run of `task` is measured, hashed: a run under other [sweep] options is another run
    (a resumable one too, by tscl up's evaluator and its stop; others hash as before it existed)."""
    subtask, thresholds = parse_task(task)
    how = {"task": f"{subtask}:{','.join(f'{t:g}' for t in thresholds)}", "eval_every": bench.eval_every,
           "episodes": bench.episodes, "max_frames": bench.max_frames}
    if bench.resumable:
        how.update(resumable=True, stop_at=bench.stop_for(task))
    return hashlib.sha256(json.dumps(how, sort_keys=True).encode()).hexdigest()[:12]


def load_sweep(path: str | Path) -> tuple[SweepConfig, list[Setting], dict, ranking.Rule | None]:
    """(measurement, settings in file order, the changes of each setting from the base, the ranking
    rule or None) from a sweep file; ValueError naming what is wrong, a setting that `tscl up` would
    refuse included."""
    from common.runtime.config import build

    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"sweep file {path}: {exc}") from None

    def table(parent: dict, key: str, where: str, example: str) -> dict:
        value = parent.get(key, {})
        if not isinstance(value, dict):
            raise ValueError(f"sweep file {path}: {where} must be a table, e.g. {example}; got {value!r}")
        return value

    tables = {"sweep", "base", "settings", "rank"}
    if set(data) - tables:
        raise ValueError(f"sweep file {path}: {', '.join(sorted(set(data) - tables))}: not known; known: {', '.join(sorted(tables))}")
    known = {f.name for f in fields(SweepConfig)} - {"systems", "config"}
    options = table(data, "sweep", "sweep", "[sweep] seeds = 2")
    unknown = set(options) - known
    if unknown:
        raise ValueError(f"[sweep] {', '.join(sorted(unknown))}: not known; known: {', '.join(sorted(known))}")
    bench = build(SweepConfig, {**options, "systems": ["up"]}, "sweep")
    base = table(data, "base", "base", "[base.a2c] lr = 1e-3")
    for t in base:
        table(base, t, f"base.{t}", "[base.a2c] lr = 1e-3")
    settings, changes = [], {}
    for name in table(data, "settings", "settings", "[settings.adam.a2c] optimizer = 'adam'"):
        tables = dict(table(data["settings"], name, f"settings.{name}", f"[settings.{name}.a2c] lr = 2e-3"))
        own = {t: table(tables, t, f"settings.{name}.{t}", f"[settings.{name}.a2c] lr = 2e-3")
               for t in tables if t != "extends"}
        parent = tables.get("extends")
        if parent is not None and (not isinstance(parent, str) or parent not in changes):
            raise ValueError(f"sweep file {path}: settings.{name}.extends must name a setting above it "
                             f"({', '.join(changes) or 'none yet'}); got {parent!r}")
        # A setting that extends another is that one's changes with its own merged over them, table by table.
        mine = {t: dict(v) for t, v in changes[parent].items()} if parent is not None else {}
        for t, values in own.items():
            mine.setdefault(t, {}).update(values)
        merged = {t: dict(base[t]) for t in base}
        for t, values in mine.items():
            merged.setdefault(t, {}).update(values)
        settings.append(Setting(name, merged))
        changes[name] = mine
    if not settings:
        raise ValueError(f"sweep file {path} has no [settings.NAME] table")
    for s in settings:
        _check_setting(s)
        for task in bench.tasks:
            try:
                check_task(task, s.tables)
            except ValueError as exc:
                raise ValueError(f"settings.{s.name}: {exc}") from None
    rule = ranking.load_rule(data.get("rank"), dict(parse_task(t) for t in bench.tasks), [s.name for s in settings])
    return bench, settings, changes, rule


def _check_setting(s: Setting) -> None:
    """Build the services' configs from the setting's tables, as `tscl up` will: a misspelt key
    fails here, not at the setting's first run, hours into the sweep. Through a TOML file, as
    the run gets them (`configs/<setting>.toml`), so the round trip is checked too."""
    import tempfile

    from common.runtime.config import dump_toml
    from services.settings import check_config

    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "setting.toml"
        config.write_text(dump_toml(s.tables))
        try:
            check_config(config)
        except ValueError as exc:
            raise ValueError(f"settings.{s.name}: {str(exc).replace(f'config file {str(config)!r}: ', '')}") from None
