"""Declarative memory of the CCL: situation → strategy chunks with reliabilities.

The chunks live in an editable TOML file (default ``model/strategies.toml``). Loading
resolves them into a dense table ``reliability[formation, disturbance, position,
strategy]`` so that a retrieval for a whole batch is one fancy-indexing operation.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from soclab.common.errors import BadInput
from soclab.model.perception import FORMATION_NAMES

STRATEGY_NAMES = ("aO", "Oa", "aOO", "OOa", "OaO", "a", "stay")
STRATEGY_CODES = {s: i for i, s in enumerate(STRATEGY_NAMES)}
DISTURBANCE_NAMES = ("none", "weak", "medium", "strong", "stochastic")
POSITION_NAMES = ("left", "centre", "right")
DEFAULT_MEMORY = Path(__file__).with_name("strategies.toml")


@dataclass(frozen=True)
class Memory:
    """Resolved declarative memory: reliabilities and the retrieval threshold."""

    reliability: np.ndarray  # (formations, disturbances, positions, strategies)
    threshold: float
    source: str


def _axis(source: str, i: int, chunk: dict, key: str, names: tuple[str, ...]) -> list[int]:
    value = chunk.get(key, "*")
    if value == "*":
        return list(range(len(names)))
    if value not in names:
        raise BadInput(
            f"{source}: field 'chunk[{i}].{key}': unknown value {value!r}; use one of {', '.join(names)} or '*'"
        )
    return [names.index(value)]


def load_memory(path: str | Path | None = None) -> Memory:
    """Read and resolve a declarative-memory file; problems raise a one-line BadInput."""
    p = Path(path) if path is not None else DEFAULT_MEMORY
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{p}: declarative-memory file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{p}: TOML syntax error: {exc}") from None
    thr = data.get("reliability_threshold", 0.5)
    if isinstance(thr, bool) or not isinstance(thr, int | float) or not 0 <= thr <= 1:
        raise BadInput(f"{p}: field 'reliability_threshold': must lie in [0, 1], got {thr!r}")
    chunks = data.get("chunk", [])
    if not isinstance(chunks, list) or not all(isinstance(c, dict) for c in chunks):
        raise BadInput(f"{p}: field 'chunk': expected an array of tables ([[chunk]] entries)")
    shape = (len(FORMATION_NAMES), len(DISTURBANCE_NAMES), len(POSITION_NAMES), len(STRATEGY_NAMES))
    rel = np.zeros(shape)
    spec = np.full(shape, -1)
    for i, c in enumerate(chunks):
        unknown = set(c) - {"formation", "disturbance", "position", "strategy", "reliability"}
        if unknown:
            raise BadInput(f"{p}: field 'chunk[{i}].{sorted(unknown)[0]}': unknown field")
        s = c.get("strategy")
        if s not in STRATEGY_CODES:
            raise BadInput(
                f"{p}: field 'chunk[{i}].strategy': unknown strategy {s!r}; use one of {', '.join(STRATEGY_NAMES)}"
            )
        r = c.get("reliability")
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0 <= r <= 1:
            raise BadInput(f"{p}: field 'chunk[{i}].reliability': must lie in [0, 1], got {r!r}")
        fs = _axis(str(p), i, c, "formation", FORMATION_NAMES)
        ds = _axis(str(p), i, c, "disturbance", DISTURBANCE_NAMES)
        ps = _axis(str(p), i, c, "position", POSITION_NAMES)
        specificity = sum(c.get(k, "*") != "*" for k in ("formation", "disturbance", "position"))
        sel = np.ix_(fs, ds, ps, [STRATEGY_CODES[s]])
        take = spec[sel] <= specificity
        rel[sel] = np.where(take, float(r), rel[sel])
        spec[sel] = np.where(take, specificity, spec[sel])
    return Memory(rel, float(thr), str(p))
