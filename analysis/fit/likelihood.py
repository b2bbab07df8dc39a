"""The likelihood of the per-participant fit: synthetic, from simulated moments.

**Counts: negative binomial with a Poisson floor.** For each level ℓ and statistic j
(crashes, strategy changes) the R simulated counts at θ give a mean μ and a variance v,
and an observed count y is scored by the negative binomial with that mean and variance
(r = μ²/(v − μ), p = μ/v). Two guards, both needed because the simulated counts of a
cell can have little or no spread (model NOTES "Sensorimotor noise"):

* v is floored at μ (a Poisson): counts of a person are at least equidispersed, and a
  simulator with zero variance would otherwise give a likelihood of 0 to any count it
  does not reproduce exactly;
* μ is floored at 0.5 / R (half a count in R runs), so a count the model never produced
  in R runs is unlikely but not impossible.

Statistics and levels are independent given θ; the log-likelihood is the sum over
observed runs: Wood's (2010) synthetic likelihood with a count distribution.

**Study trials.** The trial levels of one base level (a study's level × conditions)
share the base level's R runs per candidate (analysis/fit/bank.py ``allocate_reps``),
often one or two each. Each trial keeps its own simulated mean; the variance is
var = φ·μ with one dispersion index φ pooled over the base level's trials, and the
mean floor is 0.5 over the base level's runs (:func:`count_moments`,
:func:`floor_reps`; docs/design.md §7, "simulation budget"). A level alone in its base
(every paper level) is scored exactly as above.

**Drift excursion (``--stats counts+drift``).** Per level, the R simulated excursions
(:func:`analysis.drift_response.drift_response`) give a mean and an SD (ddof 1), and an
observed excursion is scored by that normal (Wood's Gaussian synthetic likelihood);
runs without a value are left out. The SD is floored at ``DRIFT_SD_FLOOR`` = 1 px, the
model's perceptual noise and one tick of a 60 px/s drift. Why this statistic and what
it measures: docs/recovery/fit-statistics.md.

**Smoothed moments.** :func:`smooth_grid` averages a grid's moments with the
neighbouring cells' by a separable [1, 2, 1] kernel, renormalised at the edges, so
that the posterior does not follow simulation noise where K leaves no trace.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats
from soclab.analysis.fit.bank import DRIFT_SD_FLOOR, Observed

#: Log-density given to an observed excursion when no simulated run has one (5 floor SDs).
_DRIFT_MISSING_LOGPDF = float(stats.norm.logpdf(5.0) - np.log(DRIFT_SD_FLOOR))


def count_moments(
    sims: np.ndarray, reps: np.ndarray | None = None, groups: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance (ddof 1) over the R runs of (M, L, R, S) simulated counts: (M, L, S) each.

    ``reps`` (L,): the real runs of each level along R, the rest padding (default: all
    R). ``groups`` (L,): each level's base level. The trial levels of one base (a
    study's level × conditions, each simulated a few times: analysis/fit/bank.py
    :func:`allocate_reps`) share one dispersion index, pooled over their runs
    (quasi-Poisson): var_l = φ_g · mean_l, φ_g = Σ_l Σ_r (x − mean_l)² / Σ_l (R_l − 1) mean_l
    over the levels l of base g; φ_g = 0 (the Poisson floor) when the base has no spread
    to pool. A level alone in its group keeps its own variance, which is what φ gives
    for one level.
    """
    r = sims.shape[2]
    n = np.full(sims.shape[1], r) if reps is None else np.asarray(reps)
    if (n == r).all():
        mu = sims.mean(axis=2)
        var = sims.var(axis=2, ddof=1) if r > 1 else np.zeros_like(mu)
        ss = var * (r - 1)
    else:
        real = (np.arange(r)[None, :] < n[:, None])[None, :, :, None]  # (1, L, R, 1)
        mu = np.where(real, sims, 0).sum(axis=2) / n[None, :, None]
        ss = np.where(real, (sims - mu[:, :, None, :]) ** 2, 0.0).sum(axis=2)
        var = np.where(n[None, :, None] > 1, ss / np.maximum(n - 1, 1)[None, :, None], 0.0)
    if groups is None:
        return mu, var
    groups = np.asarray(groups)
    for g in np.unique(groups):
        members = np.flatnonzero(groups == g)
        if members.size < 2:
            continue
        num = ss[:, members].sum(axis=1)
        den = ((n[members] - 1)[None, :, None] * mu[:, members]).sum(axis=1)
        phi = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        var[:, members] = phi[:, None, :] * mu[:, members]
    return mu, var


def floor_reps(reps: np.ndarray, groups: np.ndarray | None) -> np.ndarray:
    """(L,) runs behind the mean floor of each level: its base level's runs (sum over the
    base's trial levels; a level alone in its base: its own)."""
    reps = np.asarray(reps)
    if groups is None:
        return reps
    groups = np.asarray(groups)
    return np.array([reps[groups == g].sum() for g in groups])


def count_loglik(
    observed: Observed, level_ids: Sequence[str], mu: np.ndarray, var: np.ndarray, reps: int
) -> np.ndarray:
    """Negative-binomial log-likelihood of the observed counts given (M, L, S) moments.

    The mean is floored at 0.5 / ``reps`` (a number, or (L,) per level:
    :func:`floor_reps`) and the variance at the mean (a Poisson), see the module
    docstring; returns (M,).
    """
    m = mu.shape[0]
    reps = np.asarray(reps, dtype=float)
    mu = np.maximum(mu, 0.5 / (reps[None, :, None] if reps.ndim else reps))
    var = np.maximum(var, mu)
    ll = np.zeros(m)
    for li, lv in enumerate(level_ids):
        y = observed.counts.get(lv)
        if y is None or y.size == 0:
            continue
        for j in range(y.shape[1]):
            mu_j, v_j = mu[:, li, j][:, None], var[:, li, j][:, None]
            yy = y[None, :, j]
            over = v_j > mu_j * (1 + 1e-9)
            n_nb = np.where(over, mu_j**2 / np.maximum(v_j - mu_j, 1e-12), 1.0)
            p_nb = np.where(over, mu_j / v_j, 0.5)
            lp = np.where(over, stats.nbinom.logpmf(yy, n_nb, p_nb), stats.poisson.logpmf(yy, mu_j))
            ll += lp.sum(axis=1)
    return ll


def synthetic_loglik(
    observed: Observed,
    level_ids: Sequence[str],
    sims: np.ndarray,
    reps: np.ndarray | None = None,
    groups: np.ndarray | None = None,
) -> np.ndarray:
    """Synthetic log-likelihood of ``observed`` for each of M candidates.

    ``sims`` is (M, L, R, S) simulated counts in ``level_ids`` order; returns (M,).
    Negative binomial by moments, variance floored at the mean (Poisson) and the
    mean floored at 0.5 / R (see the module docstring). ``reps`` and ``groups``: a
    bank's real runs per level and base levels (:func:`count_moments`); the mean floor
    is then 0.5 over the runs of the level's base level.
    """
    n = np.full(sims.shape[1], sims.shape[2]) if reps is None else np.asarray(reps)
    mu, var = count_moments(sims, n, groups)
    return count_loglik(observed, level_ids, mu, var, reps=floor_reps(n, groups))


def drift_moments(
    sims: np.ndarray, groups: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, SD (ddof 1; 0 with fewer than 2 values) and number of the finite values of
    (M, L, R) simulated excursions: (M, L) each.

    ``groups`` (L,): each level's base level; the trial levels of one base share one SD,
    pooled over their finite values (Σ squared deviations from each level's own mean
    over Σ (n_l − 1)), as :func:`count_moments` pools the counts' dispersion.
    """
    fin = np.isfinite(sims)
    nfin = fin.sum(axis=2)
    z = np.where(fin, sims, 0.0)
    mu = z.sum(axis=2) / np.maximum(nfin, 1)
    ss = np.where(fin, (sims - mu[..., None]) ** 2, 0.0).sum(axis=2)
    sd = np.where(nfin > 1, np.sqrt(ss / np.maximum(nfin - 1, 1)), 0.0)
    if groups is not None:
        groups = np.asarray(groups)
        for g in np.unique(groups):
            members = np.flatnonzero(groups == g)
            if members.size < 2:
                continue
            df = np.maximum(nfin[:, members] - 1, 0).sum(axis=1)
            pooled = np.sqrt(ss[:, members].sum(axis=1) / np.maximum(df, 1))
            sd[:, members] = np.where(df > 0, pooled, 0.0)[:, None] * (nfin[:, members] > 0)
    return mu, sd, nfin


def drift_loglik_from_moments(
    observed: Observed,
    level_ids: Sequence[str],
    mu: np.ndarray,
    sd: np.ndarray,
    nfin: np.ndarray,
) -> np.ndarray:
    """Gaussian log-likelihood of the observed excursions given (M, L) moments; (M,).

    The SD is floored at :data:`DRIFT_SD_FLOOR`; a candidate without a simulated value
    on a level (``nfin`` 0) scores each observed value :data:`_DRIFT_MISSING_LOGPDF`.
    """
    ll = np.zeros(mu.shape[0])
    for li, lv in enumerate(level_ids):
        y = observed.drift.get(lv)
        if y is None:
            continue
        y = y[np.isfinite(y)]
        if y.size == 0:
            continue
        sd_l = np.maximum(sd[:, li], DRIFT_SD_FLOOR)
        lp = stats.norm.logpdf(y[None, :], mu[:, li, None], sd_l[:, None]).sum(axis=1)
        ll += np.where(nfin[:, li] > 0, lp, _DRIFT_MISSING_LOGPDF * y.size)
    return ll


def drift_loglik(
    observed: Observed,
    level_ids: Sequence[str],
    sims: np.ndarray,
    groups: np.ndarray | None = None,
) -> np.ndarray:
    """Gaussian synthetic log-likelihood of the drift excursions for each of M candidates.

    ``sims`` is (M, L, R) simulated excursions in ``level_ids`` order (NaN: none); returns
    (M,). Per level, the finite simulated values give a mean and an SD (ddof 1), the SD
    floored at :data:`DRIFT_SD_FLOOR`; every finite observed excursion is scored by that
    normal. A candidate with no finite simulated value on a level scores each observed
    value as :data:`_DRIFT_MISSING_LOGPDF` (5 floor SDs away). ``groups``: SDs pooled
    within base levels (:func:`drift_moments`).
    """
    return drift_loglik_from_moments(observed, level_ids, *drift_moments(sims, groups))


def smooth_grid(values: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Average each grid cell with its neighbours: a separable [1, 2, 1] kernel over the
    first two axes (K, T) of ``values`` (shape (G, G, ...)), renormalised at the edges.

    ``weights`` (shape of ``values``) weigh each cell's contribution, e.g. the number
    of simulated values behind it (0: the cell has none and does not count). Used by
    :func:`fit_observed` on the grid's simulated moments (``FitSettings.smooth``).
    """
    v = np.asarray(values, dtype=float)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=float)
    num = np.where(w > 0, v, 0.0) * w
    den = w.copy()
    for axis in (0, 1):
        num = _kernel_121(num, axis)
        den = _kernel_121(den, axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def _kernel_121(a: np.ndarray, axis: int) -> np.ndarray:
    a = np.moveaxis(a, axis, 0)
    out = 2.0 * a
    out[1:] += a[:-1]
    out[:-1] += a[1:]
    return np.moveaxis(out, 0, axis)
