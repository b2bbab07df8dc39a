"""Which implementation of the hot path runs: the compiled kernels or the numpy reference.

The engine's step and observation and the SCL's numeric steps exist twice: as numpy on
whole arrays (the reference, close to the paper's equations) and as numba kernels
compiled per ship (fast for small batches). Both give the same numbers
(tests/test_engine_compiled.py, tests/test_model_compiled.py). The kernels run unless a
caller asks for the reference or the environment sets ``SOCLAB_KERNELS=numpy``.
"""

from __future__ import annotations

import os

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
