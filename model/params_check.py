"""The one validation of model parameters, declared with pydantic (docs/design.md §4).

A model's parameters come from a script (``ModelParams.full(...)``), a file, a
database row or the command line (``--k``, ``--threshold``, ``--baseline``), and
every route is checked here, once: a pydantic model derived from the dataclass's own
fields (so a parameter added there is covered without an edit) with each parameter's
range (:data:`RULES`) and the rules between parameters. It rejects unknown keys,
naming the nearest known one, values of the wrong kind, NaN/inf and values out of
range, with the field's name, in one line (exit status 2 on the command line).
:meth:`ModelParams.validated` and :func:`model.params_input.params_from_input` both
run it; the hot path never does. The dataclass is passed in, so that
:mod:`model.params` can call this module without the two importing each other.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from functools import cache, lru_cache
from typing import Annotated, Any, Literal, TypeVar

from pydantic import AfterValidator, Field, create_model, model_validator
from pydantic_core import PydanticCustomError
from soclab.common.validation import Flag, InputModel, Number, Text, Whole, validate

P = TypeVar("P")

_TYPES: dict[Any, Any] = {float: Number, int: Whole, str: Text, bool: Flag}


def _in_unit(value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise PydanticCustomError("unit", "must lie in [0, 1], got {v}", {"v": repr(value)})
    return value


#: A finite number in [0, 1]; a finite number > 0; a finite number >= 0.
Unit = Annotated[Number, AfterValidator(_in_unit)]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]

#: The range of each parameter; a field not named here is checked by its type alone.
RULES: dict[str, Any] = {
    "variant": Literal["full", "baseline"],
    "k": Unit | None,
    "threshold": Unit | None,
    "initial_soc": Unit,
    "motor_jitter": Unit,
    "depletion_penalty": Unit,
    "colour_speeds": tuple[Positive, Positive, Positive],
    "max_press_s": Positive | None,
    **dict.fromkeys(
        ("move_sigma", "soc_sigma", "approach_s", "drift_q", "press_tolerance", "rekey_s"),
        Positive,
    ),
    **dict.fromkeys(
        (
            "goal_margin",
            "lookahead_s",
            "monitor_window_s",
            "strategy_offset",
            "retrieval_noise",
            "perception_noise",
            "soc_boost",
            "min_press_s",
            "refractory_s",
        ),
        NonNegative,
    ),
    **dict.fromkeys(
        ("window_ticks", "n_half", "history", "cycle_ticks", "field_size"),
        Annotated[Whole, Field(ge=1)],
    ),
    "motor_delay_ticks": Annotated[Whole, Field(ge=0)],
}


class _ParamsInput(InputModel):
    """What no single field can say: the rules between parameters."""

    @model_validator(mode="after")
    def _together(self) -> _ParamsInput:
        if self.variant == "full" and self.threshold is None:
            raise ValueError("field 'threshold': the full model needs a value in [0, 1]")
        if self.variant == "baseline" and self.threshold is not None:
            raise ValueError(f"field 'threshold': the baseline has no CCL, got {self.threshold!r}")
        if self.motor_jitter > 0 and self.motor_delay_ticks < 1:
            raise ValueError(
                "field 'motor_jitter': a key change can land a tick early only after a delay; "
                f"needs motor_delay_ticks >= 1, got {self.motor_delay_ticks!r}"
            )
        if self.max_press_s is not None and self.max_press_s < self.min_press_s:
            raise ValueError(
                "field 'max_press_s': a submovement cannot end before the shortest press; "
                f"needs max_press_s >= min_press_s = {self.min_press_s!r}, got {self.max_press_s!r}"
            )
        return self


def _input_type(hint: Any) -> Any:
    """The declarative type of a dataclass field's hint (float -> finite number, …)."""
    if hint in _TYPES:
        return _TYPES[hint]
    args = typing.get_args(hint)
    if args and type(None) in args:
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1 and inner[0] in _TYPES:
            return _TYPES[inner[0]] | None
    return hint


@cache
def params_input_model(cls: type) -> type[InputModel]:
    """The pydantic model of the parameter dataclass ``cls``, every field optional at its default.

    Derived from the dataclass's own fields, so a parameter added there is covered
    without an edit (by its type; :data:`RULES` adds its range).
    """
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        fields[f.name] = (RULES.get(f.name, _input_type(hints[f.name])), default)
    return create_model("ModelParamsInput", __base__=_ParamsInput, **fields)


def checked_values(cls: type, data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """Every field of ``cls`` from ``data``, checked; else a one-line BadInput from ``source``."""
    doc = validate(params_input_model(cls), dict(data), source)
    return {f.name: getattr(doc, f.name) for f in dataclasses.fields(cls)}


def check_params(params: P, source: str = "model parameters") -> P:
    """``params`` with every value checked (whole numbers as ints); else a one-line BadInput.

    The one validation of model parameters: :meth:`ModelParams.validated` and
    :func:`model.params_input.params_from_input` both come here. Parameters are
    frozen, so a set checked once is not checked again (a fit builds the same few sets
    many times).
    """
    try:
        # the value types are part of the key: 1 == True and 2 == 2.0, but a flag
        # given as 1 is refused and a whole number given as 2.0 is kept as 2
        kinds = tuple(type(getattr(params, f.name)) for f in dataclasses.fields(params))
        return _check_cached(params, kinds, source)
    except TypeError:  # an unhashable value: check it (and refuse it) uncached
        return _check(params, source)


def _check(params: P, source: str) -> P:
    values = checked_values(type(params), dataclasses.asdict(params), source)
    return dataclasses.replace(params, **values)


@lru_cache(maxsize=4096)
def _check_cached(params: P, kinds: tuple, source: str) -> P:
    return _check(params, source)
