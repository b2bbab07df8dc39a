"""Which implementation of the hot path runs: the compiled kernels or the numpy reference.

The engine's step and observation and the SCL's numeric steps exist twice: as numpy on
whole arrays (the reference, close to the paper's equations) and as numba kernels
compiled per ship (fast for small batches). Both give the same numbers
(tests/test_engine_compiled.py, tests/test_model_compiled.py). The kernels run unless a
caller asks for the reference or the environment sets ``SOCLAB_KERNELS=numpy``.
"""

from __future__ import annotations

import os
from typing import Any

from soclab.common.errors import BadInput

#: The environment variable that chooses the implementation: ``compiled`` or ``numpy``.
ENV = "SOCLAB_KERNELS"
CHOICES = ("compiled", "numpy")


def use_compiled(flag: bool | None = None) -> bool:
    """True for the compiled kernels: ``flag`` if given, else ``SOCLAB_KERNELS`` (default on)."""
    if flag is not None:
        return bool(flag)
    value = os.environ.get(ENV, "compiled").strip().lower() or "compiled"
    if value not in CHOICES:
        raise BadInput(f"{ENV}: must be 'compiled' or 'numpy', got {value!r}")
    return value == "compiled"


class BoundKernel:
    """A numba kernel called through the compiled entry point its first call chose.

    numba's dispatcher works out the types of every argument on every call (about 0.15
    µs an array, several µs for a kernel of 20 arguments), while the call sites in the
    hot path always pass the same types: arrays they made themselves, of fixed dtype and
    C order. One ``BoundKernel`` per call site (per engine or layer, not shared) lets
    the dispatcher choose, compile or load once and then calls that machine code
    directly. A call site must keep its argument types; where an array comes from a
    caller it is made C-ordered of the right dtype first (``np.ascontiguousarray``).
    """

    def __init__(self, dispatcher: Any) -> None:
        self._dispatcher = dispatcher
        self._entry: Any = None

    def __call__(self, *args: Any) -> Any:
        if self._entry is not None:
            return self._entry(*args)
        out = self._dispatcher(*args)
        sig = tuple(self._dispatcher.typeof_pyval(a) for a in args)
        overload = self._dispatcher.overloads.get(sig)
        if overload is not None:  # (else the dispatcher keeps choosing, as without this)
            self._entry = overload.entry_point
        return out
