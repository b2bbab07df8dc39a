"""The fit's starts in lockstep: each search visits what it visits alone, in fewer batches."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize
from soclab.analysis.fit.lockstep import run_in_lockstep


def _bowl(x: np.ndarray) -> np.ndarray:
    """A deterministic objective on the 0..40 lattice, vectorised as the fit's is: (2, S) -> (S,)."""
    x = np.atleast_2d(x)
    return (x[0] - 13) ** 2 + 0.5 * (x[1] - 29) ** 2 + 3 * np.cos(x[0])


def _search(start: tuple[int, int], seed: int, maxiter: int):
    def run(objective):
        return optimize.differential_evolution(
            objective,
            bounds=[(0, 40), (0, 40)],
            integrality=[True, True],
            x0=np.array(start, dtype=float),
            popsize=3,
            maxiter=maxiter,
            tol=0.0,
            polish=False,
            vectorized=True,
            updating="deferred",
            seed=np.random.default_rng(seed),
        )

    return run


def test_searches_in_lockstep_give_what_each_gives_alone_in_one_batch_per_generation():
    specs = [((2, 2), 1, 3), ((30, 5), 2, 5), ((20, 35), 3, 4)]
    alone = [_search(*sp)(_bowl) for sp in specs]
    batches: list[list[int]] = []

    def evaluate(xs):
        batches.append([x.shape[-1] for x in xs])
        return [_bowl(x) for x in xs]

    together = run_in_lockstep(evaluate, [_search(*sp) for sp in specs])
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
        assert (a.fun, a.nit, a.nfev) == (b.fun, b.nit, b.nfev)
    # one batch per generation of the longest search (and its first population), not
    # one per generation of each: 6 batches instead of 4 + 6 + 5
    assert len(batches) == max(r.nit for r in alone) + 1
    assert [len(b) for b in batches] == [3, 3, 3, 3, 2, 1]
    # every search's every call (scipy counts a vectorised generation as one) is served
    assert sum(len(b) for b in batches) == sum(r.nfev for r in alone) == 15


def test_an_error_in_a_search_is_raised_in_the_callers_thread():
    def broken(objective):
        objective(np.zeros((2, 1)))
        raise ValueError("search failed")

    with pytest.raises(ValueError, match="search failed"):
        run_in_lockstep(lambda xs: [_bowl(x) for x in xs], [broken, _search((1, 1), 0, 2)])
