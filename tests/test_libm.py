"""common.libm gives the C library's exp and log for every element, as math and numba do."""

from __future__ import annotations

import math

import numpy as np
from soclab.common import libm


def test_exp_and_log_equal_math_for_every_element() -> None:
    # numpy's own vector exp and log (used where the CPU has AVX-512) differ from the C
    # library's in the last bit for a few per cent of such inputs
    x = np.random.default_rng(0).normal(0.0, 3.0, 20_000)
    np.testing.assert_array_equal(libm.exp(x), [math.exp(v) for v in x])
    pos = np.abs(x) + 1e-300
    np.testing.assert_array_equal(libm.log(pos), [math.log(v) for v in pos])


def test_exp_and_log_broadcast_write_out_and_keep_numpys_edge_values() -> None:
    out = np.empty((2, 3))
    r = libm.exp(np.zeros((2, 3)), out=out)
    assert r is out and np.all(out == 1.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        assert libm.log(np.array([0.0]))[0] == -np.inf
        assert np.isnan(libm.log(np.array([-1.0]))[0])
        assert libm.exp(np.array([1000.0]))[0] == np.inf
    assert float(libm.log(math.e)) == 1.0
