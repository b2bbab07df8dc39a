"""JSON that both databases accept: numpy values become numbers, NaN becomes null.

PostgreSQL's JSONB rejects ``NaN`` and Python's json module cannot encode numpy
scalars, yet summaries and payloads are full of both. Every JSON column goes
through :func:`dumps_json` (it is the engines' ``json_serializer``). PostgreSQL
cannot store a NUL character in text either, so :func:`dumps_json` refuses it on
every backend (``BadInput``), before the database sees it.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays, tuples, sets and paths made plain JSON."""
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, PurePath):
        return str(obj)
    raise TypeError(f"cannot store {type(obj).__name__} as JSON: {obj!r}")


def dumps_json(obj: Any) -> str:
    """Serialise for a JSON column."""
    out = json.dumps(to_jsonable(obj), allow_nan=False, ensure_ascii=False)
    if "\\u0000" in out and _has_nul(obj):
        from soclab.common.errors import BadInput

        raise BadInput(f"text with a NUL character cannot be stored: {out[:80]}")
    return out


def refuse_nul(obj: Any, what: str) -> None:
    """``BadInput`` if any text in ``obj`` (keys included) holds a NUL character."""
    if _has_nul(obj):
        from soclab.common.errors import BadInput

        shown = json.dumps(to_jsonable(obj), ensure_ascii=False)[:80]
        raise BadInput(f"{what} contains a NUL character, which cannot be stored: {shown}")


def _has_nul(obj: Any) -> bool:
    if isinstance(obj, str):
        return "\x00" in obj
    if isinstance(obj, dict):
        return any(_has_nul(k) or _has_nul(v) for k, v in obj.items())
    if isinstance(obj, list | tuple | set | frozenset):
        return any(_has_nul(v) for v in obj)
    return False


def dumps_canonical(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces) for hashing."""
    return json.dumps(to_jsonable(obj), allow_nan=False, sort_keys=True, separators=(",", ":"))
