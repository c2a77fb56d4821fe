"""Wire messages (docs/protocol.md): typed dataclasses with one msgpack encode/decode place.

Every payload is a msgpack map with `v` (SCHEMA_VERSION) and `kind`. Arrays travel as maps
`{"dtype": str, "shape": [int, ...], "data": bytes}` (C order, little-endian); a weights
message packs all its parameters into one such array (`encode_params`). Nothing is pickled.
`decode` validates everything it reads (types, ranges, dtypes, shapes, sizes, finiteness)
and raises `MessageError` naming the first problem; receivers count and log it and keep
running. Unknown extra keys are ignored and a field with a default may be absent, so that the
schema can grow without a new version.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import zlib
from dataclasses import MISSING, dataclass
from typing import Any, ClassVar

import msgpack
import numpy as np

from common.rl.rollout import EpisodeEnd, Rollout
from common.wire.fields import (MessageError, _array, _bool, _float, _float_map, _int, _int_map, _name, _name_list,
                                _optional, _shape, _show, _text, _text_map, _wire, decode_array, encode_array)

SCHEMA_VERSION = 2


# ---------------------------------------------------------------------------------------
# messages
# ---------------------------------------------------------------------------------------


class Message:
    kind: ClassVar[str]

    def validate(self) -> None:
        """Checks that span several fields; single fields are checked when decoded."""


@dataclass(frozen=True, kw_only=True)
class Weights(Message):
    kind: ClassVar[str] = "weights"
    version: int = _wire(_int(), "policy version; increases by one per learner update")
    frames: int = _wire(_int(), "frames the learner has trained on")
    params: dict[str, np.ndarray] = _wire(
        lambda x: _params(x), "the model's state_dict, packed: `names`, `shapes` (one per name) and `values`, "
                              "one float32 array of them all in that order"
    )
    checksum: str = _wire(_text(128), "CRC-32 (8 hex digits) over names, shapes and bytes (see params_checksum)")
    sync: bool = _wire(_bool, "the learner runs sync rounds: workers wait for the next version after each rollout")
    pipeline: bool = _wire(_bool, "with sync: workers collect one rollout ahead, so each round trains rollouts one version old (V-trace)")
    frames_per_env: int = _wire(_int(1, 10_000), "steps per environment in each rollout the learner asks for (A2C's n)")
    memory_stride: int | None = _wire(
        _optional(_int(1, 10_000)), "with a recurrent model: steps between the memories each trajectory carries (a divisor "
                                    "of frames_per_env: PPO's recurrence with chunk_memory worker); nil: the first "
                                    "step's only", default=None)
    credits: dict[str, int] | None = _wire(
        _optional(lambda x: _int_map(x)), "async: per worker id, the rollouts it may have sent beyond the ones the learner "
                                          "has had (`received`); a worker not listed waits; nil: no limit", default=None)
    received: dict[str, int] | None = _wire(
        _optional(lambda x: _int_map(x)), "async: per worker id, seq + 1 of the newest rollout the learner has had from "
                                          "it; a worker not listed (or listed beyond its own count: an earlier process) "
                                          "spends its credits from where it stood when that began", default=None)
    env: dict[str, str] | None = _wire(_optional(lambda x: _text_map(x)), "the run's environments: `id`, `grid` (a digest of "
                                       "the subtask grid), `kwargs` (JSON), `count_bonus`, `wrong_end_penalty` and `room_bonus` (each only "
                                       "when not 0); a worker or evaluator with others refuses the weights; nil: not "
                                       "said", default=None)

    def validate(self) -> None:
        if self.memory_stride is not None and self.frames_per_env % self.memory_stride:
            raise MessageError(f"memory_stride {self.memory_stride} does not divide frames_per_env {self.frames_per_env}")
        if self.checksum != params_checksum(self.params):
            raise MessageError("weights checksum does not match the parameters")


def _params(x: Any) -> dict[str, np.ndarray]:
    """The packed parameters: one float32 array cut, in order, into named views of the given shapes."""
    if not isinstance(x, dict) or set(x) != {"names", "shapes", "values"}:
        raise MessageError("params must be a map of exactly names, shapes and values")
    names, shapes = x["names"], x["shapes"]
    if not isinstance(names, list) or not 0 < len(names) <= 1024:
        raise MessageError("params names must be a list of 1-1024 names")
    if not isinstance(shapes, list) or len(shapes) != len(names):
        raise MessageError(f"params shapes must be a list of one shape per name ({len(names)})")
    for k in names:
        if not isinstance(k, str) or not 0 < len(k) <= 256:
            raise MessageError(f"parameter name {_show(k)} is not a string of 1-256 characters")
    if len(set(names)) != len(names):
        raise MessageError("parameter names repeat")
    sizes = [math.prod(_shape(shape, f"shape of {name!r}")) for name, shape in zip(names, shapes)]
    values = decode_array(x["values"], "float32", 1)  # finite values checked here, once for all
    if sum(sizes) != len(values):
        raise MessageError(f"params values hold {len(values)} numbers, the shapes need {sum(sizes)}")
    ends = itertools.accumulate(sizes)
    return {name: values[end - size:end].reshape(shape) for name, shape, size, end in zip(names, shapes, sizes, ends)}


def encode_params(params: dict[str, np.ndarray]) -> dict[str, Any]:
    """Parameters as one packed float32 array (a weights message costs one array, not one per tensor).

    The array map is made here rather than by `encode_array`: joining the tensors' bytes at once
    saves a 400 KB concatenation, and fresh buffers that size cost page faults each time."""
    arrays = [np.ascontiguousarray(a, dtype="<f4") for a in params.values()]
    return {"names": list(params), "shapes": [list(a.shape) for a in arrays],
            "values": {"dtype": "float32", "shape": [sum(a.size for a in arrays)], "data": b"".join(arrays)}}


def params_checksum(params: dict[str, np.ndarray]) -> str:
    """CRC-32 against corruption (6x cheaper than blake2b on 400 KB; neither is a defence against
    a forger, which is what TLS and access control are for), as 8 hex digits."""
    crc = 0
    for name, a in params.items():
        crc = zlib.crc32(name.encode(), crc)
        crc = zlib.crc32(repr(tuple(a.shape)).encode(), crc)
        crc = zlib.crc32(np.ascontiguousarray(a, dtype="<f4").data, crc)
    return f"{crc:08x}"


def make_weights(version: int, frames: int, params: dict[str, np.ndarray], sync: bool, *, pipeline: bool = False,
                 frames_per_env: int = 5, memory_stride: int | None = None, credits: dict[str, int] | None = None,
                 received: dict[str, int] | None = None, env: dict[str, str] | None = None) -> Weights:
    return Weights(version=version, frames=frames, params=params, checksum=params_checksum(params), sync=sync,
                   pipeline=pipeline, frames_per_env=frames_per_env, memory_stride=memory_stride, credits=credits,
                   received=received, env=env)


@dataclass(frozen=True, kw_only=True)
class Trajectory(Message):
    kind: ClassVar[str] = "trajectory"
    worker: str = _wire(_name, "worker id")
    seq: int = _wire(_int(), "rollout counter of this worker, from 0")
    policy_version: int = _wire(_int(), "weights version that produced the actions")
    subtasks: list[str] = _wire(_name_list, "subtask id of each environment (length B) at the rollout's start")
    images: np.ndarray = _wire(_array("uint8", 5), "uint8 [T, B, 7, 7, 3] symbolic views before each action")
    directions: np.ndarray = _wire(_array("uint8", 2), "uint8 [T, B] agent direction 0..3")
    tokens: np.ndarray = _wire(_array("uint8", 3), "uint8 [T, B, L] mission token ids, PAD-padded")
    actions: np.ndarray = _wire(_array("uint8", 2), "uint8 [T, B] action ids, below the model's n_actions (5 on the "
                                                    "household; the learner checks)")
    rewards: np.ndarray = _wire(_array("float32", 2), "float32 [T, B] rewards")
    dones: np.ndarray = _wire(_array("bool", 2), "bool [T, B] episode ended after this action")
    logp: np.ndarray = _wire(_array("float32", 2), "float32 [T, B] behaviour log-probabilities of the actions")
    last_images: np.ndarray = _wire(_array("uint8", 4), "uint8 [B, 7, 7, 3] view after the last action")
    last_directions: np.ndarray = _wire(_array("uint8", 1), "uint8 [B]")
    last_tokens: np.ndarray = _wire(_array("uint8", 2), "uint8 [B, L]")
    memory: np.ndarray | None = _wire(_optional(_array("float32", 3)), "float32 [C, B, K] the model's recurrent state "
                                      "before steps 0, S, 2S, ... (S the weights' memory_stride, C = T / S; K = 2 x "
                                      "memory_size), or nil for a memoryless model; may be absent (nil)", default=None)

    def validate(self) -> None:
        t, b = self.actions.shape
        if t == 0 or b == 0:
            raise MessageError("a trajectory needs at least one step and one environment")
        length = self.tokens.shape[2]
        expected = {
            "images": (t, b, 7, 7, 3),
            "directions": (t, b),
            "tokens": (t, b, length),
            "rewards": (t, b),
            "dones": (t, b),
            "logp": (t, b),
            "last_images": (b, 7, 7, 3),
            "last_directions": (b,),
            "last_tokens": (b, length),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise MessageError(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        if self.memory is not None and (self.memory.shape[1] != b or self.memory.shape[0] == 0 or t % self.memory.shape[0]):
            raise MessageError(f"memory has shape {self.memory.shape}, expected [C, {b}, K]: one row per environment "
                               f"at C chunk starts, C dividing the {t} steps")
        if len(self.subtasks) != b:
            raise MessageError(f"subtasks has {len(self.subtasks)} entries, expected one per environment ({b})")
        if max(self.directions.max(), self.last_directions.max()) > 3:
            raise MessageError("directions must be in 0..3")
        if (self.logp > 0).any():
            raise MessageError("behaviour log-probabilities must be <= 0")

    def rollout(self) -> Rollout:
        return Rollout(**{f.name: getattr(self, f.name) for f in dataclasses.fields(Rollout)})

    @classmethod
    def from_rollout(cls, r: Rollout, *, worker: str, seq: int, policy_version: int, subtasks: list[str]) -> Trajectory:
        return cls(
            worker=worker,
            seq=seq,
            policy_version=policy_version,
            subtasks=subtasks,
            **{f.name: getattr(r, f.name) for f in dataclasses.fields(Rollout)},
        )


@dataclass(frozen=True, kw_only=True)
class Episode(Message):
    kind: ClassVar[str] = "episode"
    worker: str = _wire(_name, "worker id")
    env: int = _wire(_int(0, 4095), "environment slot in the worker")
    subtask: str = _wire(_name, "subtask id")
    ret: float = _wire(_float(-1e6, 1e6), "episode return")
    success: bool = _wire(_bool, "mission accomplished")
    length: int = _wire(_int(0, 10**7), "steps in the episode")
    seed: int = _wire(_int(), "reset seed (training range)")
    policy_version: int = _wire(_int(), "weights version at the episode's end")
    outcome: str = _wire(_text(32), "success | wrong_object | wrong_appliance | timeout")

    @classmethod
    def from_end(cls, e: EpisodeEnd, *, worker: str, policy_version: int) -> Episode:
        return cls(worker=worker, policy_version=policy_version, **dataclasses.asdict(e))


@dataclass(frozen=True, kw_only=True)
class Assignment(Message):
    kind: ClassVar[str] = "assignment"
    worker: str = _wire(_name, "worker id the assignment is for")
    env: int = _wire(_int(-1, 4095), "environment slot, or -1 for every slot of the worker")
    subtask: str = _wire(_name, "subtask id to run")
    episodes: int = _wire(_int(1, 10**6), "episodes to run before the teacher decides again (the slot keeps it meanwhile)")
    teacher_step: int = _wire(_int(), "teacher step: episode results the teacher has seen (decisions at one join share it)")


@dataclass(frozen=True, kw_only=True)
class Decision(Message):
    kind: ClassVar[str] = "decision"
    teacher_step: int = _wire(_int(), "teacher step: episode results the teacher has seen (decisions at one join share it)")
    curriculum: str = _wire(_name, "curriculum name")
    worker: str = _wire(_name, "worker the decision is for")
    env: int = _wire(_int(-1, 4095), "environment slot, -1 for all")
    subtask: str = _wire(_name, "chosen subtask")
    reward: float | None = _wire(_optional(_float()), "teacher reward of the update behind the decision, or nil")
    q: dict[str, float] = _wire(_float_map, "subtask -> Q value")
    probs: dict[str, float] = _wire(_float_map, "subtask -> selection probability")
    frames: int = _wire(_int(), "learner frames when decided")
    time: float = _wire(_float(0.0), "unix time of the decision")


@dataclass(frozen=True, kw_only=True)
class Metrics(Message):
    kind: ClassVar[str] = "metrics"
    source: str = _wire(_name, "who measured: learner, eval, teacher or a worker id (also the key's last chunk)")
    version: int = _wire(_int(), "policy version (teacher: its step)")
    frames: int = _wire(_int(), "learner frames (a worker: the frames it collected)")
    time: float = _wire(_float(0.0), "unix time")
    values: dict[str, float] = _wire(_float_map, "namespaced metric name -> value (docs/metrics)")


KINDS: dict[str, type[Message]] = {m.kind: m for m in (Weights, Trajectory, Episode, Assignment, Decision, Metrics)}


def encode(msg: Message) -> bytes:
    body: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": msg.kind}
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        if isinstance(value, np.ndarray):
            value = encode_array(value)
        elif f.name == "params":
            value = encode_params(value)
        body[f.name] = value
    return msgpack.packb(body, use_bin_type=True)


def json_line(msg: Message) -> str:
    """A message without arrays (a decision, an episode) as one JSON line: the decisions log, `tscl monitor --json`."""
    return json.dumps({"v": SCHEMA_VERSION, "kind": msg.kind, **vars(msg)}) + "\n"


def decode(payload: bytes, expected: type[Message], max_bytes: int | None = None) -> Any:
    """The message of kind `expected` in `payload`, fully validated, or MessageError."""
    if max_bytes is not None and len(payload) > max_bytes:
        raise MessageError(f"{expected.kind} payload of {len(payload)} bytes exceeds the limit of {max_bytes}")
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise MessageError(f"not valid msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(body, dict):
        raise MessageError(f"payload must be a msgpack map, got {type(body).__name__}")
    if body.get("v") != SCHEMA_VERSION:
        raise MessageError(f"schema version {_show(body.get('v'))} is not supported (expected {SCHEMA_VERSION})")
    if body.get("kind") != expected.kind:
        raise MessageError(f"kind {_show(body.get('kind'))} where {expected.kind!r} was expected")
    values = {}
    for f in dataclasses.fields(expected):
        if f.name not in body:
            if f.default is not MISSING:
                values[f.name] = f.default
                continue
            raise MessageError(f"{expected.kind}: missing field {f.name!r}")
        try:
            values[f.name] = f.metadata["check"](body[f.name])
        except MessageError as exc:
            raise MessageError(f"{expected.kind}.{f.name}: {exc}") from None
    msg = expected(**values)
    msg.validate()
    return msg


def protocol_markdown() -> str:
    """The field-by-field message reference of docs/protocol.md, generated from the dataclasses above."""
    import typing

    lines = []
    for kind, cls in KINDS.items():
        lines += [f"### `{kind}` ({cls.__name__})", "", "| field | type | meaning |", "| --- | --- | --- |",
                  f"| `v` | int | schema version, {SCHEMA_VERSION} |", f"| `kind` | str | `\"{kind}\"` |"]
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            hint = hints[f.name]
            name = ("array" if hint is np.ndarray else "array or nil" if hint == np.ndarray | None
                    else str(hint).replace("typing.", "").replace(" | None", " or nil") if "None" in str(hint)
                    else getattr(hint, "__name__", str(hint)).replace("typing.", ""))
            if f.name == "params":
                name = "packed arrays"
            lines.append(f"| `{f.name}` | {name} | {f.metadata['doc']} |")
        lines.append("")
    return "\n".join(lines)
