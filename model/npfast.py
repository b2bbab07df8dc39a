"""numpy's ``count_nonzero`` without its Python dispatch layer, for the per-tick path.

``np.count_nonzero(a)`` (no axis) hands ``a`` to the C function below after a Python
wrapper and an array-function dispatch; at one agent the wrapper costs about four times
the count itself, and the per-tick path asks "any agent?" several times a tick. The
result is the same number.
"""

from __future__ import annotations

try:  # numpy >= 2
    from numpy._core.multiarray import count_nonzero
except ImportError:  # numpy 1.26
    from numpy.core.multiarray import count_nonzero  # type: ignore[no-redef]

__all__ = ["count_nonzero"]
