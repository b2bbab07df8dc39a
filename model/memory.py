"""Declarative memory of the CCL: situation → strategy chunks with reliabilities.

The chunks live in an editable TOML file (default ``model/strategies.toml``). Loading
resolves them into a dense table ``reliability[formation, disturbance, position,
strategy]`` so that a retrieval for a whole batch is one fancy-indexing operation.
The file's shape is declared by :class:`MemoryInput` (unknown keys are errors naming the
nearest known key; docs/design.md §4.3).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import Field, ValidationInfo, field_validator
from soclab.common.errors import BadInput
from soclab.common.validation import InputModel, Number, Text, validate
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


class ChunkInput(InputModel):
    """One ``[[chunk]]``: a situation (each axis a name or '*') and a strategy's reliability."""

    formation: Text = "*"
    disturbance: Text = "*"
    position: Text = "*"
    strategy: Text
    reliability: Annotated[Number, Field(ge=0, le=1)]

    @field_validator("formation", "disturbance", "position")
    @classmethod
    def _axis(cls, v: str, info: ValidationInfo) -> str:
        names = _AXES[info.field_name]
        if v != "*" and v not in names:
            raise ValueError(f"unknown value {v!r}; use one of {', '.join(names)} or '*'")
        return v

    @field_validator("strategy")
    @classmethod
    def _strategy(cls, v: str) -> str:
        if v not in STRATEGY_CODES:
            raise ValueError(f"unknown strategy {v!r}; use one of {', '.join(STRATEGY_NAMES)}")
        return v


class MemoryInput(InputModel):
    """A declarative-memory file."""

    reliability_threshold: Annotated[Number, Field(ge=0, le=1)] = 0.5
    chunk: list[ChunkInput] = []


_AXES: dict[str, tuple[str, ...]] = {
    "formation": FORMATION_NAMES,
    "disturbance": DISTURBANCE_NAMES,
    "position": POSITION_NAMES,
}


def load_memory(path: str | Path | None = None) -> Memory:
    """Read and resolve a declarative-memory file; problems raise a one-line BadInput."""
    p = Path(path) if path is not None else DEFAULT_MEMORY
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{p}: declarative-memory file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{p}: cannot read the declarative-memory file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{p}: TOML syntax error: {exc}") from None
    doc = validate(MemoryInput, data, str(p))
    shape = (len(FORMATION_NAMES), len(DISTURBANCE_NAMES), len(POSITION_NAMES), len(STRATEGY_NAMES))
    rel = np.zeros(shape)
    spec = np.full(shape, -1)
    for c in doc.chunk:
        axes = [
            list(range(len(names))) if getattr(c, key) == "*" else [names.index(getattr(c, key))]
            for key, names in _AXES.items()
        ]
        specificity = sum(getattr(c, key) != "*" for key in _AXES)
        sel = np.ix_(*axes, [STRATEGY_CODES[c.strategy]])
        take = spec[sel] <= specificity
        rel[sel] = np.where(take, c.reliability, rel[sel])
        spec[sel] = np.where(take, specificity, spec[sel])
    return Memory(rel, float(doc.reliability_threshold), str(p))
