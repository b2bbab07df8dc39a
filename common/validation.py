"""Declarative validation of user input: pydantic v2 models turned into one-line errors.

Level files, declarative memory, fit settings, session options and model parameters are
described by pydantic models built on :class:`InputModel` (unknown keys forbidden, values
frozen). :func:`validate` runs such a model and turns the first problem into a
:class:`~soclab.common.errors.BadInput` of one line naming the file, the field's path and
the value, as every bad input must be (exit status 2, docs/design.md §8). An unknown key
names the nearest known one (``did you mean 'marker'?``), since a misspelled key that is
silently dropped is a level nobody meant to run.

Validation runs when input is loaded, never in the hot path.
"""

from __future__ import annotations

import difflib
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, TypeVar

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, ValidationError
from pydantic import Strict as NoCoercion
from pydantic_core import PydanticCustomError
from soclab.common.errors import BadInput

M = TypeVar("M", bound=BaseModel)


class InputModel(BaseModel):
    """Base of every input model: unknown keys are errors, NaN/inf are never numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _show(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _number(value: Any) -> float:
    """A finite int or float; bools and strings are not numbers in an input file."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PydanticCustomError("number", "expected a number, got {v}", {"v": _show(value)})
    value = float(value)
    if not math.isfinite(value):
        raise PydanticCustomError("finite", "must be finite, got {v}", {"v": _show(value)})
    return value


def _whole(value: Any) -> int:
    number = _number(value)
    if number != int(number):
        raise PydanticCustomError("whole", "expected a whole number, got {v}", {"v": _show(value)})
    return int(number)


#: A finite number (int or float in the file, float here).
Number = Annotated[float, BeforeValidator(_number)]
#: A whole number (``3`` or ``3.0`` in the file).
Whole = Annotated[int, BeforeValidator(_whole)]


def _no_nul(value: str) -> str:
    """Text may not hold NUL: PostgreSQL cannot store it, and no file means it."""
    if "\x00" in value:
        raise PydanticCustomError("nul", "text may not contain NUL, got {v}", {"v": _show(value)})
    return value


#: A string, never coerced from another type, without NUL characters.
Text = Annotated[str, NoCoercion(), AfterValidator(_no_nul)]
#: true or false, never coerced from 0/1 or "yes".
Flag = Annotated[bool, NoCoercion()]


def field_path(loc: Sequence[str | int]) -> str:
    """``('drift', 0, 'marker')`` -> ``drift[0].marker``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (through list, tuple, Optional, Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    if typing.get_origin(annotation) is Annotated:
        return _models_in(typing.get_args(annotation)[0])
    found: list[type[BaseModel]] = []
    if typing.get_origin(annotation) is not None or isinstance(annotation, types.UnionType):
        for arg in typing.get_args(annotation):
            found += _models_in(arg)
    return found


def _model_at(model: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The model that validates the table at ``loc`` (None if it is no model's table)."""
    current: type[BaseModel] | None = model
    for part in loc:
        if isinstance(part, int):
            continue  # an entry of an array of tables has the array's model
        if current is None or part not in current.model_fields:
            return None
        inner = _models_in(current.model_fields[part].annotation)
        current = inner[0] if inner else None
    return current


def known_fields(model: type[BaseModel], loc: Sequence[str | int]) -> list[str]:
    """The keys the table at ``loc`` may hold."""
    at = _model_at(model, loc)
    return list(at.model_fields) if at is not None else []


def nearest(word: str, choices: Sequence[str]) -> str | None:
    """The known key closest to a misspelled one, if any is close."""
    hit = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return hit[0] if hit else None


def _problem(model: type[BaseModel], err: Mapping[str, Any]) -> str:
    """One clause for one pydantic error, in the project's wording."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    loc = tuple(err["loc"])
    if kind == "extra_forbidden":
        key = str(loc[-1])
        known = known_fields(model, loc[:-1])
        hint = nearest(key, known)
        if hint:
            return f"unknown field '{key}' (did you mean '{hint}'?)"
        return f"unknown field '{key}'; known fields: {', '.join(known)}"
    if kind == "missing":
        parent = _model_at(model, loc[:-1])
        if parent is not None and _models_in(parent.model_fields[str(loc[-1])].annotation):
            return f"missing table [{field_path(loc)}]"
        return "missing (required)"
    if kind in ("number", "finite", "whole", "nul"):
        return err["msg"]
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    if kind in bounds:
        limit = next(iter(ctx.values()))
        got = f"{value:g}" if isinstance(value, int | float) else _show(value)
        return f"must be {bounds[kind]} {limit:g}, got {got}"
    if kind == "literal_error":
        return f"must be {ctx.get('expected')}, got {_show(value)}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"expected a table, got {_show(value)}"
    if kind in ("list_type", "tuple_type"):
        return f"expected an array, got {_show(value)}"
    if kind in ("too_short", "too_long"):
        n = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        return f"expected {'at least' if kind == 'too_short' else 'at most'} {n} entries, got {_show(value)}"
    if kind in ("string_type", "bool_type", "int_type", "float_type"):
        what = {"string_type": "a string", "bool_type": "true or false"}.get(kind, "a number")
        return f"expected {what}, got {_show(value)}"
    if kind == "value_error":
        return str(ctx.get("error", err["msg"]))
    if "got " in err["msg"]:  # our own errors (PydanticCustomError) say it all
        return str(err["msg"])
    return f"{err['msg']}, got {_show(value)}"


def one_line(
    model: type[BaseModel],
    exc: ValidationError,
    source: str,
    prefix: str = "",
    names: Mapping[str, str] | None = None,
) -> BadInput:
    """The first validation problem as one line: ``source: field 'path': problem``.

    ``names`` renames the top-level field as the user wrote it (``probe_every`` ->
    ``--probe-every``).
    """
    errors = exc.errors(include_url=False)
    # a misspelled key usually explains a "missing" one beside it: name it first
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = tuple(err["loc"])
    if names and loc and loc[0] in names:
        loc = (names[str(loc[0])], *loc[1:])
    path = field_path(loc)
    where = f"{prefix}{path}" if path else prefix.rstrip(".")
    problem = _problem(model, err).replace("\n", " ")
    return BadInput(f"{source}: field '{where}': {problem}" if where else f"{source}: {problem}")


def validate(
    model: type[M],
    data: Any,
    source: str,
    prefix: str = "",
    names: Mapping[str, str] | None = None,
) -> M:
    """Validate ``data`` with ``model``; raise a one-line BadInput on the first problem.

    ``prefix`` is put before each field path (e.g. ``"--"`` or ``"params."``) so the
    message names the field as the user wrote it.
    """
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise one_line(model, exc, source, prefix, names) from None
