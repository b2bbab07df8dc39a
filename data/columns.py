"""The frame and model-frame columns, defined once from the schema, and their conversions.

Every writer and reader of per-tick rows uses these definitions: the recorder's
validation, the writer's bulk inserts, rescue files, the frame checksum, replay and
the model-results recorder. They are read off :mod:`data.schema`'s tables, so a
column added there reaches all of them (docs/design.md §6).

The frame checksum (``soclab-frames-v2``, docs/design.md §7) is SHA-256 over the
scheme name and, per data column in schema order (``tick, t, x, y, input, drift,
crash, suspended``), the column name, a zero byte and the SHA-256 digest of the
column's values in their canonical little-endian dtype (:data:`FRAME_DTYPES`:
``int64`` tick, ``float64`` floats, ``int8`` input, ``uint8`` booleans). Floats
are canonicalised by adding ``0.0`` (so ``-0.0`` and ``0.0``, which SQLite may
store alike, hash alike); nothing is rounded, so equal checksums mean bit-equal
trajectories. Hashing per column lets the recorder stream it tick by tick
(:class:`FrameDigest`) and replay compute it from whole arrays, with one result.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Mapping, Sequence
from itertools import repeat
from typing import Any

import numpy as np
from soclab.common.errors import BadInput
from soclab.data.schema import Frame, ModelFrame
from sqlalchemy import Boolean, Float, Integer, SmallInteger, String, Table


def _numpy_dtype(table: Table, name: str) -> str:
    """The canonical numpy dtype of a per-tick column, from its SQL type."""
    t = table.c[name].type
    if isinstance(t, Boolean):
        return "u1"
    if isinstance(t, SmallInteger):  # before Integer: SmallInteger is one
        return "<i1"
    if isinstance(t, Integer):
        return "<i8"
    if isinstance(t, Float):
        return "<f8"
    if isinstance(t, String):
        return "O"
    raise TypeError(f"column {table.name}.{name} has no per-tick dtype ({t!r})")


_FRAME = Frame.__table__
_MODEL_FRAME = ModelFrame.__table__

#: Every column of ``frame`` in schema order, ``run_id`` first (bulk inserts, rescue files).
FRAME_COLUMNS: tuple[str, ...] = tuple(c.name for c in _FRAME.columns)
#: Every column of ``model_frame`` in schema order, ``run_id`` first.
MODEL_FRAME_COLUMNS: tuple[str, ...] = tuple(c.name for c in _MODEL_FRAME.columns)
#: The per-tick data of a frame (without ``run_id``), in checksum order.
FRAME_DATA_COLUMNS: tuple[str, ...] = FRAME_COLUMNS[1:]
#: The per-tick data of a model frame (without ``run_id``).
MODEL_DATA_COLUMNS: tuple[str, ...] = MODEL_FRAME_COLUMNS[1:]
#: Canonical numpy dtype of each frame data column.
FRAME_DTYPES: dict[str, str] = {n: _numpy_dtype(_FRAME, n) for n in FRAME_DATA_COLUMNS}
#: Canonical numpy dtype of each model-frame data column (``O`` for text).
MODEL_DTYPES: dict[str, str] = {n: _numpy_dtype(_MODEL_FRAME, n) for n in MODEL_DATA_COLUMNS}
#: Model-frame float columns (NaN is stored as NULL).
MODEL_FLOAT_COLUMNS: tuple[str, ...] = tuple(n for n, d in MODEL_DTYPES.items() if d == "<f8")
#: Longest strategy name the model_frame table holds.
STRATEGY_MAX_LEN: int = int(_MODEL_FRAME.c["strategy"].type.length or 16)

CHECKSUM_SCHEME = "soclab-frames-v2"


# ------------------------------------------------------------------ canonical values
def canonical(name: str, values: Any) -> np.ndarray:
    """Frame column ``name`` in its canonical dtype (floats with -0.0 made 0.0)."""
    dtype = FRAME_DTYPES[name]
    arr = np.asarray(values)
    if dtype == "<f8":
        arr = arr.astype(np.float64) + 0.0
    return np.ascontiguousarray(arr.astype(dtype))


class FrameDigest:
    """The ``soclab-frames-v2`` checksum, fed tick by tick or in column batches.

    Single rows are only appended to a list (the 60 Hz loop pays a list append);
    they are hashed in one numpy pass when a batch arrives or the digest is read.
    """

    def __init__(self) -> None:
        self._col = {name: hashlib.sha256() for name in FRAME_DATA_COLUMNS}
        self._pending: list[Sequence[Any]] = []
        self.n = 0

    def add_row(self, row: Sequence[Any]) -> None:
        """One tick's data columns in :data:`FRAME_DATA_COLUMNS` order."""
        self._pending.append(row)
        self.n += 1

    def add_columns(self, columns: Mapping[str, Any] | Sequence[Any]) -> None:
        """Many ticks: a mapping by name, or a sequence in :data:`FRAME_DATA_COLUMNS` order."""
        self._drain()
        cols = _by_name(columns)
        n = int(np.asarray(cols["tick"]).size)
        for name in FRAME_DATA_COLUMNS:
            self._col[name].update(canonical(name, cols[name]).tobytes())
        self.n += n

    def _drain(self) -> None:
        if not self._pending:
            return
        cols = list(zip(*self._pending, strict=True))
        self._pending = []
        for name, values in zip(FRAME_DATA_COLUMNS, cols, strict=True):
            self._col[name].update(canonical(name, values).tobytes())

    def hexdigest(self) -> str:
        """The checksum of everything added so far."""
        self._drain()
        h = hashlib.sha256(CHECKSUM_SCHEME.encode())
        for name in FRAME_DATA_COLUMNS:
            h.update(name.encode() + b"\0")
            h.update(self._col[name].digest())
        return h.hexdigest()


def _by_name(columns: Mapping[str, Any] | Sequence[Any]) -> Mapping[str, Any]:
    if isinstance(columns, Mapping):
        return columns
    return dict(zip(FRAME_DATA_COLUMNS, columns, strict=True))


def frames_checksum(frames: Mapping[str, Any]) -> str:
    """The ``soclab-frames-v2`` checksum of whole frame columns (module docstring)."""
    d = FrameDigest()
    d.add_columns(frames)
    return d.hexdigest()


# ------------------------------------------------------------- value conversions
def finite(name: str, value: Any) -> float:
    """A frame float that must be finite (``ValueError`` otherwise)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"frame column {name} must be finite, got {value}")
    return value


def opt_float(value: Any) -> float | None:
    """A nullable float: ``None`` and NaN become ``None`` (SQL NULL)."""
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else value


def text(value: Any, what: str, max_len: int) -> str:
    """``value`` as text that fits its column on every backend (SQLite would not check)."""
    out = str(value)
    if not out or len(out) > max_len:
        raise BadInput(f"{what} {out!r} must be 1-{max_len} characters")
    if "\x00" in out:  # PostgreSQL cannot store it; SQLite would, so refuse it everywhere
        raise BadInput(f"{what} {out!r} contains a NUL character")
    return out


def tick_array(run_id: int, tick: Any, last: int) -> np.ndarray:
    """Ticks as int64, strictly increasing and after ``last`` (``ValueError`` otherwise)."""
    ticks = np.array(tick, dtype=np.int64, copy=True).reshape(-1)
    if ticks.size and (ticks[0] <= last or (ticks.size > 1 and np.any(np.diff(ticks) <= 0))):
        raise ValueError(f"run {run_id}: ticks must increase strictly (last stored {last})")
    return ticks


def column(run_id: int, name: str, value: Any, n: int, dtype: Any) -> np.ndarray:
    """A scalar broadcast to ``n`` values, or an array of exactly ``n``, as ``dtype``."""
    arr = np.asarray(value)
    if arr.ndim == 0:
        return np.full(n, arr.item(), dtype=dtype)
    if arr.shape != (n,):
        raise ValueError(f"run {run_id}: column {name} has shape {arr.shape}, expected ({n},)")
    return arr.astype(dtype, copy=True)


def float_column(
    run_id: int, name: str, value: Any, n: int, *, allow_nan: bool = True
) -> np.ndarray:
    """A float64 column; with ``allow_nan=False`` every value must be finite."""
    arr = column(run_id, name, value, n, np.float64)
    if not allow_nan and not np.isfinite(arr).all():
        raise ValueError(f"run {run_id}: column {name} must be finite")
    return arr


def strategy_column(strategy: Any, n: int) -> np.ndarray:
    """Strategy names (or None) as an object column of ``n`` values."""
    if strategy is None or isinstance(strategy, str):
        if isinstance(strategy, str):
            text(strategy, "strategy", STRATEGY_MAX_LEN)
        return np.full(n, strategy, dtype=object)
    out = np.empty(n, dtype=object)
    values = list(strategy)
    if len(values) != n:
        raise ValueError(f"strategy column has {len(values)} values, expected {n}")
    out[:] = [
        None
        if v is None or (isinstance(v, float) and math.isnan(v))
        else text(v, "strategy", STRATEGY_MAX_LEN)
        for v in values
    ]
    return out


def column_values(col: np.ndarray) -> list[Any]:
    """A numpy column as Python values, NaN as None (SQL NULL) for float columns."""
    if col.dtype.kind == "f" and np.isnan(col).any():
        return [None if v != v else v for v in col.tolist()]
    return col.tolist()


def rows(run_id: int, columns: Sequence[np.ndarray]) -> Iterable[tuple[Any, ...]]:
    """Column arrays of one run (without run_id) as row tuples in schema order."""
    return zip(repeat(run_id), *(column_values(c) for c in columns), strict=False)


def frame_arrays(df: Any) -> dict[str, np.ndarray]:
    """Frame data columns of a DataFrame (from :func:`data.read.frames`) as arrays."""
    return {name: df[name].to_numpy() for name in FRAME_DATA_COLUMNS}
