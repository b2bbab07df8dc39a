"""The study-file schema: pydantic models of a TOML study file, and its error lines.

A study file (see ``levels/studies/*.toml``, and :mod:`levels.study` for what it
means) is validated here with ``extra="forbid"`` everywhere, so a misspelt key is
an error, never silently ignored. :func:`one_line` turns pydantic's first error into
the project's one-line form naming the file, the field and the value, and for an
unknown key suggests the nearest known one (docs/design.md §8: bad input exits 2).
"""

from __future__ import annotations

import difflib
import re
import types
import typing
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from soclab.common.validation import Flag, Number, Text, Whole

#: Built-in factors and their values. ``drift = "off"`` removes every drift zone;
#: ``input_noise`` sets the level's stochastic input noise to a preset of
#: levels.format.NOISE_PRESETS ("none" switches all input noise off).
BUILTIN_FACTORS: dict[str, tuple[str, ...]] = {
    "drift": ("on", "off"),
    "input_noise": ("none", "weak", "strong"),
}
ORDERS = ("fixed", "random", "counterbalanced")
#: Caps that keep a study a study: a session of more trials or probes is a typo
#: (``repetitions = 1e9``) and would never end; planning it would not either.
MAX_REPETITIONS = 1_000
MAX_TRIALS = 5_000
MAX_PROBES_PER_TRIAL = 500
MAX_PROBES = 20_000
#: The shortest period of ``every_s``: a probe pauses the game, and its answer plus
#: the 1 s countdown take longer than this.
MIN_EVERY_S = 2.0
MAX_SEED = 2**63 - 1
_ID = r"^[a-z0-9][a-z0-9_\-]{0,63}$"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]{0,63}$")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


#: Longest break a study may ask for: an hour; beyond that a value is a typo.
MAX_BREAK_S = 3600.0


class Breaks(_Strict):
    """``[study] breaks``: the least time the break screen stays before SPACE continues.

    ``between_trials``: between two trials of a block; ``between_blocks``: before each
    block's first trial (also after the practice). Unset: the session's
    ``--break-seconds`` (default 10 s).
    """

    between_trials: float | None = Field(default=None, ge=0, le=MAX_BREAK_S)
    between_blocks: float | None = Field(default=None, ge=0, le=MAX_BREAK_S)


class StudyMeta(_Strict):
    """``[study]``: what the study is, its breaks, and the master seed its run seeds derive from."""

    id: Annotated[Text, Field(pattern=_ID)]
    title: Annotated[Text, Field(max_length=200)] = ""
    description: Annotated[Text, Field(max_length=10_000)] = ""
    version: Annotated[Whole, Field(ge=1)] = 1
    master_seed: Annotated[Whole, Field(ge=0, le=MAX_SEED)] = 0
    scale: Literal["1-7", "0-100"] = "1-7"
    breaks: Breaks = Field(default_factory=Breaks)


class ProbeSpec(_Strict):
    """``[blocks.probes]``: which SoC probes every trial of a block has.

    ``level``: keep the probes the level file places; ``at_y``: probes at these
    positions; ``every_s``: a probe every T seconds of play; ``after_trial``: one at
    the level end, asking about the whole trial.
    """

    level: Flag = True
    at_y: Annotated[list[Number], Field(max_length=MAX_PROBES_PER_TRIAL)] = Field(
        default_factory=list
    )
    every_s: Annotated[Number, Field(ge=MIN_EVERY_S)] | None = None
    after_trial: Flag = False

    @field_validator("at_y")
    @classmethod
    def _non_negative(cls, v: list[float]) -> list[float]:
        bad = [y for y in v if y < 0]
        if bad:
            raise ValueError(f"probe positions must be >= 0, got {bad[0]:g}")
        return v


class Block(_Strict):
    """``[[blocks]]``: levels crossed with the factors' values, repeated, ordered.

    ``set`` overrides level fields for every trial of the block, as dotted paths
    (``"ship.steer_speed" = 100``, ``"drift[0].strength" = 90``).
    """

    name: Text
    levels: list[Text] = Field(min_length=1, max_length=MAX_TRIALS)
    factors: dict[str, list[Text]] = Field(default_factory=dict)
    overrides: dict[str, Any] = Field(default_factory=dict, alias="set")
    repetitions: Annotated[Whole, Field(ge=1, le=MAX_REPETITIONS)] = 1
    order: Literal["fixed", "random", "counterbalanced"] = "fixed"
    probes: ProbeSpec = Field(default_factory=ProbeSpec)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not _NAME.match(v):
            raise ValueError("a block name is 1-64 letters, digits, '_' or '-'")
        return v

    @field_validator("factors")
    @classmethod
    def _values(cls, v: dict[str, list[str]]) -> dict[str, list[str]]:
        for name, values in v.items():
            if not values:
                raise ValueError(f"factor {name!r} lists no values")
            if len(set(values)) != len(values):
                raise ValueError(f"factor {name!r} lists a value twice: {values}")
        return v


class StudyFile(_Strict):
    """A whole study file: ``[study]``, optional custom ``[factors]``, ``[[blocks]]``.

    A custom factor maps each value to level-field overrides:
    ``[factors.speed] slow = { "ship.descent_speed" = 150 }``.
    """

    study: StudyMeta
    factors: dict[str, dict[str, dict[str, Any]]] = Field(default_factory=dict)
    blocks: list[Block] = Field(min_length=1, max_length=MAX_TRIALS)


# ------------------------------------------------------------------ error lines
def _known_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """The keys allowed in the table at ``loc`` (for "did you mean")."""
    tp: Any = model
    for part in loc:
        while True:
            origin = typing.get_origin(tp)
            if origin in (list, dict):
                tp = typing.get_args(tp)[-1]
                break
            if origin in (typing.Union, types.UnionType):
                tp = next(a for a in typing.get_args(tp) if a is not type(None))
                continue
            break
        if isinstance(part, int) or not (isinstance(tp, type) and issubclass(tp, BaseModel)):
            continue
        fields = tp.model_fields
        name = next((n for n, f in fields.items() if part in (n, f.alias)), None)
        if name is None:
            return []
        tp = fields[name].annotation
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [f.alias or n for n, f in tp.model_fields.items()]
    return []


def dotted(loc: tuple[Any, ...]) -> str:
    """A location as the user writes it: ``blocks[0].probes.every_s``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def one_line(source: str, exc: ValidationError) -> str:
    """The first validation error as one line: file, field, problem, value, suggestion."""
    err = exc.errors()[0]
    loc = tuple(err["loc"])
    where = dotted(loc)
    if err["type"] == "extra_forbidden":
        known = _known_keys(StudyFile, loc[:-1])
        near = difflib.get_close_matches(str(loc[-1]), known, n=1, cutoff=0.5)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        return f"{source}: field '{where}': unknown key{hint} (known: {', '.join(known)})"
    if err["type"] == "missing":
        return f"{source}: field '{where}': missing (required)"
    msg = str(err["msg"]).removeprefix("Value error, ")
    if "got " in msg:  # the shared validators (common.validation) name the value
        return f"{source}: field '{where}': {msg}"
    return f"{source}: field '{where}': {msg}, got {err.get('input')!r:.80}"


def suggest(word: str, choices: typing.Iterable[str]) -> str:
    """``; did you mean 'x'?`` for the nearest choice, or ""."""
    near = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f"; did you mean '{near[0]}'?" if near else ""
