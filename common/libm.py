"""``exp`` and ``log`` of float64 arrays with the C library's results, on every CPU.

The model computes the same numbers three ways, which must agree bit for bit: numpy on
a batch's arrays (the reference), Python floats for a batch of one, and numba kernels.
Python's ``math`` and numba call the C library's ``exp`` and ``log``. numpy does too on
most CPUs, but where the CPU has AVX-512 numpy dispatches ``np.exp`` and ``np.log`` of
float64 arrays to its own vector code, whose results differ from the C library's in
the last bit for a few per cent of the inputs (measured: 4.7 % for exp, 0.2 % for log
on normal inputs). A one-bit difference in a precision or a likelihood can, many ticks
later, flip a decision, so the same seed would give another run in a batch than alone,
or on another machine.

:func:`exp` and :func:`log` are numpy ufuncs compiled by numba from ``math.exp`` and
``math.log``: they broadcast, take ``out=`` and run in C like ``np.exp``, and give the C
library's result for each element. numba is imported at their first call (its import
and the cached compile cost about half a second), so importing soclab stays light.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = ["exp", "log"]


@lru_cache(maxsize=1)
def _ufuncs() -> tuple[np.ufunc, np.ufunc]:
    from numba import vectorize

    sig = ["float64(float64)"]
    made = vectorize(sig, cache=True)(_exp), vectorize(sig, cache=True)(_log)
    # numba wraps the ufunc in a DUFunc that can compile more types; the types are
    # fixed here, and the plain ufunc underneath is called without that layer
    return tuple(getattr(f, "ufunc", f) for f in made)  # type: ignore[return-value]


def _exp(x: float) -> float:
    return math.exp(x)


def _log(x: float) -> float:
    return math.log(x)


def exp(x: Any, out: np.ndarray | None = None) -> np.ndarray:
    """eˣ per element, as the C library's ``exp`` (and ``math.exp``) gives it."""
    return _ufuncs()[0](x, out=out)


def log(x: Any, out: np.ndarray | None = None) -> np.ndarray:
    """ln x per element, as the C library's ``log`` (and ``math.log``) gives it; x ≤ 0
    gives −inf or nan, as ``np.log`` does."""
    return _ufuncs()[1](x, out=out)
