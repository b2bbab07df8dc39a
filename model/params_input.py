"""Model parameters from user input: a file, a database row, the command line.

:func:`params_from_input` turns a table of parameters into :class:`ModelParams` and
:func:`params_from_options` the command line's ``--k``, ``--threshold`` and
``--baseline``; both go through the one validation of :mod:`model.params_check`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from soclab.common.errors import BadInput
from soclab.model.params import ModelParams
from soclab.model.params_check import checked_values

#: K and the CCL threshold of a full model given without them: the paper's middle cell.
DEFAULT_K = 0.5
DEFAULT_THRESHOLD = 0.5


def params_from_input(data: Mapping[str, Any], source: str = "model parameters") -> ModelParams:
    """ModelParams from user data; any problem is a one-line BadInput naming the field."""
    if not isinstance(data, Mapping):
        raise BadInput(f"{source}: expected a table of model parameters, got {data!r:.80}")
    defaults = {f.name: f.default for f in dataclasses.fields(ModelParams)}
    return ModelParams(**checked_values(ModelParams, defaults | dict(data), source))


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
