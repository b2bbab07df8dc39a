"""The ratings profile's exact gradient agrees with finite differences of its value."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize
from soclab.analysis.fit.ratings import (
    RatingData,
    RatingMapping,
    _unpack,
    rating_inputs,
    ratings_loglik_of,
    ratings_neg_and_grad,
)


def test_ratings_gradient_is_the_derivative_of_the_ratings_loglik():
    rng = np.random.default_rng(5)
    n, levels, reps = 60, 4, 7
    y = rng.integers(0, 5, n)
    data = RatingData(
        level_index=rng.integers(0, levels, n),
        probe=np.zeros(n, dtype=np.int64),
        y=y,
        crashed=rng.random(n) < 0.3,
        categories=np.arange(2, 7),
    )
    parts = rng.random((levels, reps, 1, 2))
    parts[0, 2] = np.nan  # a run that did not answer: no weight
    inputs = rating_inputs(data, parts, (rng.random((levels, reps)) < 0.3).astype(int))
    for x in (np.array([0.3, 12.0, 2.0, 0.1, -0.5, 0.3]), np.array([0.8, -4.0, -1.0, 1, 1, 1])):
        f, g = ratings_neg_and_grad(x, data, inputs)
        w, b, cuts = _unpack(x)
        assert f == pytest.approx(
            -ratings_loglik_of(RatingMapping(w, b, cuts, data.categories), data, inputs)
        )
        num = optimize.approx_fprime(x, lambda z: ratings_neg_and_grad(z, data, inputs)[0], 1e-7)
        np.testing.assert_allclose(g, num, rtol=1e-4, atol=1e-3)
