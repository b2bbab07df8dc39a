"""The one validation of model parameters, declared with pydantic (docs/design.md §4).

A model's parameters come from a script (``ModelParams.full(...)``), a file, a
database row or the command line (``--k``, ``--threshold``, ``--baseline``), and
every route is checked here, once: a pydantic model derived from the dataclass's own
fields (so a parameter added there is covered without an edit) with each parameter's
range (:data:`RULES`) and the rules between parameters. It rejects unknown keys,
naming the nearest known one, values of the wrong kind, NaN/inf and values out of
range, with the field's name, in one line (exit status 2 on the command line).
:meth:`ModelParams.validated` and :func:`params_from_input` both run it; the hot
path never does.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from functools import cache, lru_cache
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, create_model, model_validator
from pydantic_core import PydanticCustomError
from soclab.common.errors import BadInput
from soclab.common.validation import Flag, InputModel, Number, Text, Whole, validate
from soclab.model.params import ModelParams

#: K and the CCL threshold of a full model given without them: the paper's middle cell.
DEFAULT_K = 0.5
DEFAULT_THRESHOLD = 0.5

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
    "colour_speeds": tuple[Positive, Positive, Positive],
    **dict.fromkeys(("move_sigma", "soc_sigma", "approach_s", "drift_q"), Positive),
    **dict.fromkeys(
        (
            "goal_margin",
            "lookahead_s",
            "monitor_window_s",
            "strategy_offset",
            "retrieval_noise",
            "perception_noise",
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
def params_input_model() -> type[InputModel]:
    """The pydantic model of ModelParams' fields, every one optional at its default.

    Derived from the dataclass's own fields, so a parameter added there is covered
    without an edit (by its type; :data:`RULES` adds its range).
    """
    hints = typing.get_type_hints(ModelParams)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(ModelParams):
        default = f.default if f.default is not dataclasses.MISSING else None
        fields[f.name] = (RULES.get(f.name, _input_type(hints[f.name])), default)
    return create_model("ModelParamsInput", __base__=_ParamsInput, **fields)


def _checked(data: Mapping[str, Any], source: str) -> dict[str, Any]:
    doc = validate(params_input_model(), dict(data), source)
    return {f.name: getattr(doc, f.name) for f in dataclasses.fields(ModelParams)}


@lru_cache(maxsize=4096)
def check_params(params: ModelParams, source: str = "model parameters") -> ModelParams:
    """``params`` with every value checked (whole numbers as ints); else a one-line BadInput.

    The one validation of model parameters: :meth:`ModelParams.validated` and
    :func:`params_from_input` both come here. Parameters are frozen, so a set checked
    once is not checked again (a fit builds the same few sets many times).
    """
    return dataclasses.replace(params, **_checked(dataclasses.asdict(params), source))


def params_from_input(data: Mapping[str, Any], source: str = "model parameters") -> ModelParams:
    """ModelParams from user data; any problem is a one-line BadInput naming the field."""
    if not isinstance(data, Mapping):
        raise BadInput(f"{source}: expected a table of model parameters, got {data!r:.80}")
    defaults = {f.name: f.default for f in dataclasses.fields(ModelParams)}
    return ModelParams(**_checked(defaults | dict(data), source))


def params_from_options(
    k: float | None = None, threshold: float | None = None, baseline: bool = False
) -> ModelParams:
    """The model of the command-line options ``--k``, ``--threshold`` and ``--baseline``.

    The baseline (SCL only, dynamic K) takes neither K nor a threshold; the full model
    takes each, 0.5 (the paper's middle cell) when not given.
    """
    if baseline:
        if k is not None or threshold is not None:
            raise BadInput("--baseline has no K or threshold: give --baseline or --k/--threshold")
        return ModelParams.baseline()
    return ModelParams.full(
        k=DEFAULT_K if k is None else k,
        threshold=DEFAULT_THRESHOLD if threshold is None else threshold,
    )
