"""Model parameters from user input (a file, a database row, a script), validated declaratively.

:class:`~soclab.model.params.ModelParams` checks its own ranges (``validated``). What it
cannot do as a dataclass is say which key was misspelled: ``ModelParams(**data)`` with
an unknown key is a TypeError, and a string or NaN where a number goes slips into the
hot path's arithmetic. :func:`params_from_input` is the one way user data becomes
parameters: a pydantic model derived from the dataclass's own fields (so a parameter
added there is covered here without an edit) rejects unknown keys, naming the nearest
known one, values of the wrong kind and NaN/inf, with the field's name, in one line;
then ModelParams' own range checks run. Validation happens once, at load.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from functools import cache
from typing import Any

from pydantic import create_model
from soclab.common.errors import BadInput
from soclab.common.validation import Flag, InputModel, Number, Text, Whole, validate
from soclab.model.params import ModelParams

_TYPES: dict[Any, Any] = {float: Number, int: Whole, str: Text, bool: Flag}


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
    """The pydantic model of ModelParams' fields, every one optional at its default."""
    hints = typing.get_type_hints(ModelParams)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(ModelParams):
        default = f.default if f.default is not dataclasses.MISSING else None
        fields[f.name] = (_input_type(hints[f.name]), default)
    return create_model("ModelParamsInput", __base__=InputModel, **fields)


def params_from_input(data: Mapping[str, Any], source: str = "model parameters") -> ModelParams:
    """ModelParams from user data; any problem is a one-line BadInput naming the field."""
    if not isinstance(data, Mapping):
        raise BadInput(f"{source}: expected a table of model parameters, got {data!r:.80}")
    doc = validate(params_input_model(), dict(data), source)
    given = {name: getattr(doc, name) for name in doc.model_fields_set}
    try:
        return ModelParams(**given).validated()
    except BadInput as exc:
        raise BadInput(f"{source}: {exc}") from None
