"""The checks of single wire fields and the array format (docs/protocol.md), for `common.wire.messages`.

Each check takes a decoded msgpack value and returns it (or an array made from it), or raises
`MessageError` naming what is wrong; `_wire` attaches one to a message field with its meaning.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, field
from typing import Any, Callable

import numpy as np

from common.wire import topics

MAX_NAME = 64
MAX_MAP_ENTRIES = 2048
"""Entries of a name -> number map: an evaluation's metrics on every subtask with outcome counts (docs/metrics) fit."""
_ALLOWED_DTYPES = {"uint8", "int32", "int64", "float32", "bool"}


class MessageError(ValueError):
    """A payload that is not a valid message of the expected kind."""


# ---------------------------------------------------------------------------------------
# field checks: each takes the raw msgpack value and returns the typed value or raises
# ---------------------------------------------------------------------------------------


def _int(lo: int = 0, hi: int = 2**63 - 1) -> Callable[[Any], int]:
    def check(x: Any) -> int:
        if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
            raise MessageError(f"expected an integer in [{lo}, {hi}], got {_show(x)}")
        return x

    return check


def _float(lo: float = -math.inf, hi: float = math.inf) -> Callable[[Any], float]:
    def check(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise MessageError(f"expected a number, got {_show(x)}")
        x = float(x)
        if not math.isfinite(x) or not lo <= x <= hi:
            raise MessageError(f"expected a finite number in [{lo}, {hi}], got {x}")
        return x

    return check


def _optional(check: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda x: None if x is None else check(x)


def _bool(x: Any) -> bool:
    if not isinstance(x, bool):
        raise MessageError(f"expected a boolean, got {_show(x)}")
    return x


def _name(x: Any) -> str:
    """An id that may become a key-expression chunk (worker, subtask, curriculum): topics' rule."""
    try:
        return topics.check_name(x, "name")
    except ValueError as exc:
        raise MessageError(str(exc)) from None


def _text(limit: int) -> Callable[[Any], str]:
    def check(x: Any) -> str:
        if not isinstance(x, str) or len(x) > limit:
            raise MessageError(f"expected a string of at most {limit} characters, got {_show(x)}")
        return x

    return check


def _float_map(x: Any) -> dict[str, float]:
    if not isinstance(x, dict) or len(x) > MAX_MAP_ENTRIES:
        raise MessageError(f"expected a map of at most {MAX_MAP_ENTRIES} names to numbers, got {_show(x)}")
    return {_key(k): _float()(v) for k, v in x.items()}


def _int_map(x: Any) -> dict[str, int]:
    if not isinstance(x, dict) or len(x) > MAX_MAP_ENTRIES:
        raise MessageError(f"expected a map of at most {MAX_MAP_ENTRIES} names to integers, got {_show(x)}")
    return {_name(k): _int()(v) for k, v in x.items()}


def _text_map(x: Any) -> dict[str, str]:
    if not isinstance(x, dict) or len(x) > 16:
        raise MessageError(f"expected a map of at most 16 names to strings, got {_show(x)}")
    return {_key(k): _text(1024)(v) for k, v in x.items()}


def _key(x: Any) -> str:
    """A map key such as a subtask id or a namespaced metric name (`losses/policy`)."""
    if not isinstance(x, str) or not 0 < len(x) <= MAX_NAME or not x.isprintable():
        raise MessageError(f"expected a key of 1-{MAX_NAME} printable characters, got {_show(x)}")
    return x


def _name_list(x: Any) -> list[str]:
    if not isinstance(x, list) or len(x) > 4096:
        raise MessageError(f"expected a list of names, got {_show(x)}")
    return [_name(s) for s in x]


def _show(x: Any) -> str:
    text = repr(x)
    return text if len(text) <= 60 else text[:57] + "..."


def encode_array(a: np.ndarray) -> dict[str, Any]:
    a = np.ascontiguousarray(a)
    if a.dtype.name not in _ALLOWED_DTYPES:
        raise MessageError(f"dtype {a.dtype} cannot travel; allowed: {sorted(_ALLOWED_DTYPES)}")
    return {"dtype": a.dtype.name, "shape": list(a.shape), "data": a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()}


def decode_array(x: Any, dtype: str | None = None, ndim: int | None = None) -> np.ndarray:
    """An array from its wire map; read-only view over the payload bytes (copy before writing)."""
    if not isinstance(x, dict) or set(x) != {"dtype", "shape", "data"}:
        raise MessageError("expected an array map with exactly dtype, shape and data")
    dt, shape, data = x["dtype"], x["shape"], x["data"]
    if dt not in _ALLOWED_DTYPES or (dtype is not None and dt != dtype):
        raise MessageError(f"array dtype {_show(dt)} not allowed here; expected {dtype or sorted(_ALLOWED_DTYPES)}")
    _shape(shape, "array shape")
    if ndim is not None and len(shape) != ndim:
        raise MessageError(f"array must have {ndim} dimensions, got shape {shape}")
    if not isinstance(data, bytes):
        raise MessageError("array data must be raw bytes")
    np_dtype = np.dtype(dt).newbyteorder("<")
    if len(data) != math.prod(shape) * np_dtype.itemsize:
        raise MessageError(f"array data has {len(data)} bytes, shape {shape} of {dt} needs {math.prod(shape) * np_dtype.itemsize}")
    a = np.frombuffer(data, dtype=np_dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise MessageError("array contains NaN or infinity")
    return a


def _shape(x: Any, what: str) -> list[int]:
    if not isinstance(x, list) or len(x) > 8 or not all(
        isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= 2**31 for n in x
    ):
        raise MessageError(f"{what} must be a list of at most 8 non-negative integers, got {_show(x)}")
    return x


def _array(dtype: str, ndim: int) -> Callable[[Any], np.ndarray]:
    return lambda x: decode_array(x, dtype, ndim)


def _wire(check: Callable[[Any], Any], doc: str, default: Any = MISSING) -> Any:
    """A message field: its wire check and a one-line meaning (the protocol docs use both); a
    field with a default is optional on the wire (a later addition that older peers do not send)."""
    return field(default=default, metadata={"check": check, "doc": doc})
