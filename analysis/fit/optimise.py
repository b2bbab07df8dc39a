"""The optimiser of the per-participant fit: a grid, differential evolution, the posterior.

θ = (K, threshold) lives on a lattice of step 1/40 (0.025) in [0, 1]²: the threshold
acts only through HL SoC, which moves in steps of 0.1 (eq. 7 as implemented), so a
finer step cannot be identified, and the lattice makes caching exact.

1. A 10 × 10 grid of cell midpoints (0.05, 0.15, …, 0.95) is evaluated in one batch.
   It gives the starting points and the uncertainty.
2. ``scipy.optimize.differential_evolution`` (``integrality`` on the lattice indices,
   ``vectorized=True`` with ``updating="deferred"`` so that a whole generation is
   simulated as one batch per level, ``polish=False``: the objective is piecewise
   constant, a gradient polish would be meaningless) is started from each of the
   ``starts`` best distinct grid points, each start with its own seed from the fit's
   SeedSequence. The starts run in lockstep (:mod:`analysis.fit.lockstep`): the
   generations of all starts are simulated as one batch per level, and each start
   visits what it would visit alone.
3. The estimate is the best lattice point evaluated anywhere (grid or DE).

**Uncertainty.** The likelihood on the grid, normalised under a flat prior, is an
approximate posterior: its mean, SD and the 2.5 % / 97.5 % points of each marginal.
(The objective is a step function, so a curvature-based standard error is undefined.)
With ``smooth`` (the default) the posterior and the choice of DE starts use the grid's
smoothed moments (:func:`analysis.fit.likelihood.smooth_grid`); the best lattice point,
its log-likelihood, AIC and BIC come from the point's own simulations either way.

**Model comparison.** AIC = 2k − 2 ln L and BIC = k ln n − 2 ln L with k = 2 for the
full model and 0 for the baseline, n = the number of observed values scored. With
``--stats counts+ratings`` (analysis/fit/ratings.py) both models also count the
judgement and mapping parameters profiled at each θ (w_peak, slope, cut points), and
the counts-only fit is reported beside it (``ratings["without_ratings"]``).

PyBADS, which docs/design.md §7 allows, is not offered: the objective is piecewise
constant on a lattice, which BADS's surrogate does not model, and differential
evolution on the lattice meets the recovery goals (docs/recovery/).
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field
from scipy import optimize
from soclab.analysis.fit.bank import BASELINE, GRID_INDEX, LATTICE, Observed, SimBank, point_of
from soclab.analysis.fit.likelihood import (
    count_loglik,
    count_moments,
    drift_loglik,
    drift_loglik_from_moments,
    drift_moments,
    floor_reps,
    smooth_grid,
    synthetic_loglik,
)
from soclab.analysis.fit.lockstep import run_in_lockstep
from soclab.common.errors import BadInput
from soclab.common.validation import Flag, InputModel, Whole, validate

Count = Annotated[Whole, Field(ge=1)]


class FitSettingsInput(InputModel):
    """What a fit's settings may be (from the command line, recovery or a script)."""

    sim_reps: Count = 10
    seed: Annotated[Whole, Field(ge=0)] = 20210
    starts: Count = 2
    popsize: Count = 6
    maxiter: Count = 8
    stats: Literal["counts", "counts+drift", "counts+ratings"] = "counts"
    smooth: Flag = True


@dataclass
class FitSettings:
    """Knobs of one fit; defaults are the ones ``soclab fit`` uses."""

    sim_reps: int = 10
    seed: int = 20210
    starts: int = 2
    popsize: int = 6
    maxiter: int = 8
    stats: str = "counts"
    #: Smooth the grid's simulated moments over neighbouring cells before the posterior
    #: (see the module docstring, "Uncertainty"); the best lattice point is unaffected.
    smooth: bool = True

    def validated(self) -> FitSettings:
        """These settings, checked by :class:`FitSettingsInput` (one-line BadInput)."""
        validate(FitSettingsInput, asdict(self), "fit settings")
        return self

    @property
    def use_drift(self) -> bool:
        return self.stats == "counts+drift"

    @property
    def use_ratings(self) -> bool:
        return self.stats == "counts+ratings"


@dataclass
class FitResult:
    participant: str
    k: float
    threshold: float
    loglik: float
    aic: float
    bic: float
    uncertainty: dict[str, Any]
    baseline_loglik: float
    baseline_aic: float
    baseline_bic: float
    n_counts: int
    n_evaluations: int
    n_simulated_runs: int
    seconds: float
    starts: list[dict[str, Any]]
    level_ids: list[str]
    settings: dict[str, Any]
    run_ids: list[int] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    n_drift_values: int = 0
    n_ratings: int = 0
    #: ``--stats counts+ratings``: the judgement and mapping parameters at the estimate,
    #: the ratings log-likelihood, the baseline's mapping, and the counts-only fit's
    #: K, threshold, AIC and BIC (the comparison "without the ratings")
    ratings: dict[str, Any] | None = None
    #: simulated runs per candidate, summed over levels (analysis/fit/bank.py allocate_reps)
    runs_per_candidate: int = 0

    @property
    def preferred(self) -> str:
        """The model with the lower AIC (ties: the simpler baseline)."""
        return "full" if self.aic < self.baseline_aic else BASELINE

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["preferred_by_aic"] = self.preferred
        d["delta_aic_full_minus_baseline"] = self.aic - self.baseline_aic
        return d


def _grid_indices() -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a in GRID_INDEX for b in GRID_INDEX]


def _smoothed_grid_loglik(
    observed: Observed, bank: SimBank, grid: list[tuple[int, int]], use_drift: bool
) -> np.ndarray:
    """Log-likelihood on the grid from simulated moments smoothed over neighbouring cells.

    See ``FitSettings.smooth``: each cell's mean and variance are averaged with its
    eight neighbours' (:func:`smooth_grid`) before the counts and excursions are scored.
    """
    g = GRID_INDEX.size
    counts = bank.stats(grid)
    mu, var = count_moments(counts, bank.rep_counts, bank.groups)
    shape = mu.shape
    mu = smooth_grid(mu.reshape(g, g, *shape[1:])).reshape(shape)
    var = smooth_grid(var.reshape(g, g, *shape[1:])).reshape(shape)
    reps = floor_reps(bank.rep_counts, bank.groups)
    ll = count_loglik(observed, bank.level_ids, mu, var, reps=reps)
    if use_drift:
        dmu, dsd, nfin = drift_moments(bank.drift(grid), bank.groups)
        lshape = dmu.shape
        n = nfin.reshape(g, g, -1).astype(float)
        dmu = smooth_grid(dmu.reshape(g, g, -1), n).reshape(lshape)
        dvar = smooth_grid((dsd**2).reshape(g, g, -1), np.maximum(n - 1, 0)).reshape(lshape)
        present = np.isfinite(dmu)
        ll = ll + drift_loglik_from_moments(
            observed,
            bank.level_ids,
            np.where(present, dmu, 0.0),
            np.sqrt(np.nan_to_num(dvar, nan=0.0)),
            present.astype(np.int64),
        )
    return ll


def fit_observed(
    observed: Observed,
    bank: SimBank,
    settings: FitSettings | None = None,
) -> FitResult:
    """Fit the full model and score the baseline for one participant's counts."""
    s = (settings or FitSettings()).validated()
    t0 = time.perf_counter()
    if not observed.counts:
        raise BadInput(f"participant {observed.participant}: no usable runs to fit")
    missing = [lv for lv in observed.level_ids if lv not in bank.level_ids]
    if missing:
        raise BadInput(f"fit: levels {missing} are not in the simulation bank")
    runs0 = bank.n_simulated_runs
    evaluated: dict[tuple[int, int], float] = {}
    term = None
    if s.use_ratings:
        from soclab.analysis.fit.ratings import RatingData, RatingsTerm

        data = RatingData.from_observed(observed, bank.level_ids)
        if not data.ok:
            raise BadInput(
                f"participant {observed.participant}: --stats counts+ratings: {data.reason}"
            )
        term = RatingsTerm(data, bank)

    def total_loglik(indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        ll = synthetic_loglik(
            observed, bank.level_ids, bank.stats(indices), bank.rep_counts, bank.groups
        )
        if s.use_drift:
            ll = ll + drift_loglik(observed, bank.level_ids, bank.drift(indices), bank.groups)
        if term is not None:
            ll = ll + term.loglik(indices)
        return ll

    def loglik_of(indices: list[tuple[int, int]]) -> np.ndarray:
        todo = [i for i in dict.fromkeys(indices) if i not in evaluated]
        if todo:
            ll = total_loglik(todo)
            evaluated.update(zip(todo, ll.tolist(), strict=True))
        return np.array([evaluated[i] for i in indices])

    # 1. the grid: starting points and the approximate posterior (simulated in one
    # batch per level with the baseline, which step 3 scores)
    grid = _grid_indices()
    bank.ensure([*grid, None])
    ll_grid = loglik_of(grid)
    if s.smooth:
        ll_grid = _smoothed_grid_loglik(observed, bank, grid, s.use_drift)
        if term is not None:  # the ratings term is profiled per cell, not smoothed
            ll_grid = ll_grid + term.loglik(grid)
    w = np.exp(ll_grid - ll_grid.max())
    w /= w.sum()
    pts = np.array([point_of(i) for i in grid])
    uncertainty: dict[str, Any] = {
        "method": "flat-prior posterior on the 10x10 grid of cell midpoints"
    }
    for j, name in enumerate(("k", "threshold")):
        mean = float(np.sum(w * pts[:, j]))
        sd = float(np.sqrt(np.sum(w * (pts[:, j] - mean) ** 2)))
        vals = np.unique(pts[:, j])
        marg = np.array([w[pts[:, j] == v].sum() for v in vals])
        cdf = np.cumsum(marg)
        lo = float(vals[np.searchsorted(cdf, 0.025)])
        hi = float(vals[min(np.searchsorted(cdf, 0.975), vals.size - 1)])
        uncertainty[name] = {"posterior_mean": mean, "sd": sd, "ci95": [lo, hi]}

    # 2. differential evolution on the lattice from the best grid points
    order = np.argsort(-ll_grid, kind="stable")
    start_points = [grid[i] for i in order[: s.starts]]
    ss = np.random.SeedSequence([s.seed, zlib.crc32(observed.participant.encode())])
    start_info = []

    def lattice_points(x: np.ndarray) -> list[tuple[int, int]]:
        xx = np.atleast_2d(np.asarray(x).T) if np.ndim(x) == 2 else np.atleast_2d(x)
        return [(int(round(a)), int(round(b))) for a, b in xx]

    def evaluate(xs: list[np.ndarray]) -> list[np.ndarray]:
        """One generation of every running start, simulated as one batch."""
        idx = [lattice_points(x) for x in xs]
        loglik_of([i for ii in idx for i in ii])
        return [-np.array([evaluated[i] for i in ii]) for ii in idx]

    def search(start: tuple[int, int], child: np.random.SeedSequence) -> Any:
        def run(objective: Any) -> Any:
            return optimize.differential_evolution(
                objective,
                bounds=[(0, LATTICE), (0, LATTICE)],
                integrality=[True, True],
                x0=np.array(start, dtype=float),
                popsize=s.popsize,
                maxiter=s.maxiter,
                tol=0.0,
                atol=1e-9,
                polish=False,
                vectorized=True,
                updating="deferred",
                seed=np.random.Generator(np.random.PCG64(child)),
            )

        return run

    children = ss.spawn(len(start_points))
    found = run_in_lockstep(
        evaluate, [search(st, ch) for st, ch in zip(start_points, children, strict=True)]
    )
    for start, res in zip(start_points, found, strict=True):
        best = (int(round(res.x[0])), int(round(res.x[1])))
        start_info.append(
            {
                "start": list(point_of(start)),
                "optimum": list(point_of(best)),
                "loglik": -float(res.fun),
                "generations": int(res.nit),
                "objective_calls": int(res.nfev),
            }
        )

    # 3. the best lattice point evaluated anywhere
    best_idx, best_ll = max(evaluated.items(), key=lambda kv: (kv[1], -kv[0][0], -kv[0][1]))
    k_hat, t_hat = point_of(best_idx)
    base_ll = float(total_loglik([None])[0])
    n_drift = observed.n_drift if s.use_drift else 0
    n_ratings = term.data.n if term is not None else 0
    n = observed.n_counts + n_drift + n_ratings
    k_full, k_base = 2, 0
    ratings = None
    if term is not None:
        mapping, base_mapping = term.mapping(best_idx), term.mapping(None)
        k_full += mapping.n_params
        k_base += base_mapping.n_params
        counts_only = fit_observed(observed, bank, replace(s, stats="counts"))
        ratings = {
            "judgement_form": "peak_end",
            "mapping": mapping.as_dict(),
            "loglik_ratings": float(term.loglik([best_idx])[0]),
            "baseline_mapping": base_mapping.as_dict(),
            "baseline_loglik_ratings": float(term.loglik([None])[0]),
            "n_params_full": k_full,
            "without_ratings": {
                "k": counts_only.k,
                "threshold": counts_only.threshold,
                "loglik": counts_only.loglik,
                "aic": counts_only.aic,
                "bic": counts_only.bic,
                "baseline_aic": counts_only.baseline_aic,
                "baseline_bic": counts_only.baseline_bic,
                "preferred_by_aic": counts_only.preferred,
                "posterior_mean_k": counts_only.uncertainty["k"]["posterior_mean"],
                "posterior_mean_threshold": counts_only.uncertainty["threshold"]["posterior_mean"],
            },
        }
    log_n = float(np.log(max(n, 1)))
    return FitResult(
        participant=observed.participant,
        k=float(k_hat),
        threshold=float(t_hat),
        loglik=float(best_ll),
        aic=2.0 * k_full - 2.0 * best_ll,
        bic=k_full * log_n - 2.0 * best_ll,
        uncertainty=uncertainty,
        baseline_loglik=base_ll,
        baseline_aic=2.0 * k_base - 2.0 * base_ll,
        baseline_bic=k_base * log_n - 2.0 * base_ll,
        n_counts=observed.n_counts,
        n_evaluations=len(evaluated),
        n_simulated_runs=bank.n_simulated_runs - runs0,
        seconds=time.perf_counter() - t0,
        starts=start_info,
        level_ids=observed.level_ids,
        settings=asdict(s),
        run_ids=list(observed.run_ids),
        skipped=list(observed.skipped),
        n_drift_values=n_drift,
        n_ratings=n_ratings,
        ratings=ratings,
        runs_per_candidate=int(bank.rep_counts.sum()),
    )
