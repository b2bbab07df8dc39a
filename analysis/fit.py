"""Per-participant fit of K and the CCL threshold by simulation (SPEC §7).

**Data.** Per level, the participant's crash count and strategy-change count of
each completed run (the shared measures of :mod:`analysis.measures`, computed from
the recorded input exactly as for the model). Runs of the practice level and of
levels that are not bundled, or whose content hash differs from the bundled level,
are left out (and listed).

**Model.** The full model (CCL + SCL) with fixed K ∈ [0, 1] and CCL threshold
T ∈ [0, 1]; the competitor is the baseline (SCL only, dynamic K, no CCL), which has
no free parameter.

**Likelihood: synthetic, negative binomial with a Poisson floor.** At a candidate
θ, R runs per level are simulated with :func:`model.agent.simulate`; for each level
ℓ and statistic j (crashes, strategy changes) the simulated counts give a mean μ and
a variance v, and an observed count y is scored by the negative binomial with that
mean and variance (r = μ²/(v − μ), p = μ/v). Two guards, both needed because the
simulated counts of a cell can have little or no spread (a noise-free model, or a
level where the model's sensorimotor noise rarely changes the outcome; model NOTES
"Sensorimotor noise"):

* v is floored at μ (a Poisson): counts of a person are at least equidispersed, and
  a simulator with zero variance would otherwise give a likelihood of 0 to any
  count it does not reproduce exactly;
* μ is floored at 0.5 / R (half a count in R runs), so a count the model never
  produced in R runs is unlikely but not impossible.

Statistics and levels are treated as independent given θ; the log-likelihood is
the sum over observed runs. This is Wood's (2010) synthetic likelihood with a
count distribution instead of a Gaussian.

**Optional statistic: the drift excursion (``--stats counts+drift``).** The counts
carry almost nothing about K (mean crashes and strategy changes by K differ by less
than 0.03 and 0.05 per run; r(K) ≈ 0.25 in recovery). K weighs bottom-up evidence
in the drift inference (eq. 1) and is the gain of LL SoC (eq. 5), so it shows in how
fast compensation takes hold when a drift starts. The statistic is
:func:`analysis.measures.drift_response`: the peak |x − x at entry| over the first
0.75 s in each drift zone, computed from the frames' x and y exactly as for humans
(mean over a level's zones; every paper level has at most one, b none). Measured on
the six paper levels, 20 seeds per K, threshold 0.5, the full model (px, mean ± SD
for K = 0.1 / 0.3 / 0.5 / 0.7 / 0.9):

* d and e (unmarked medium, 60 px/s): 19.1 ± 0.9 / 17.3 ± 1.0 / 16.7 ± 1.0 / 16.7 / 16.7
  (Spearman ρ with K −0.55, one-way F 21.7);
* f (unmarked light): 14.2 ± 1.9 / 13.1 ± 0.6 / 12.6 ± 0.6 / 12.6 / 12.7 (ρ −0.51, F 8.6);
* a (marked light): 13.5 ± 1.6 / 12.8 / 12.6 / 12.7 / 12.8 (ρ −0.17, F 3.0);
* c (stochastic): 18.3 ± 4.0 at every K (no effect, F 0.0).

So a low K lets the drift carry the ship further before the SCL has inferred it;
from K ≈ 0.5 on the inference is as fast as the 15-tick window allows and K no
longer shows (at K = 0 the excursion is 28.6 px on d). Later windows (1–10 s), the
mean excursion and the displacement at the end of the window were measured too and
carry no K effect beyond seed noise (obstacle passing and CCL strategies dominate).

Per level, the R simulated excursions give a mean and an SD (ddof 1) and an observed
excursion is scored by that normal (Wood's Gaussian synthetic likelihood), added to
the count log-likelihood; runs without a value (no zone, or a crash at the entry)
are left out. The SD is floored at 1 px (``DRIFT_SD_FLOOR``): the model enters each
zone at the same x in every seed, so the simulated SD can be near 0, and 1 px is the
perceptual noise of the model (model NOTES item 28) and one tick of a 60 px/s drift,
the resolution of the statistic. The simulations are the same as for the counts
(the bank always stores both), so common random numbers and the cache are unchanged.

*Default: counts.* With ``counts+drift`` the excursion dominates the information
about K, and for a human it also reflects reaction time and steering habits the
model does not have (the model's excursion is a few pixels for every K ≥ 0.5); a
human who reacts slower than the model would be fitted a low K for that reason
alone. It is therefore an option to use knowingly, not the default, and SPEC §7's
data (counts) stay the default. BIC counts the drift values in n when they are used.

Recovery, posterior mean (``soclab recover --n 50 --reps 1,3,10,20 --stats
counts+drift --replications 3``, sim-reps 10, smoothed moments; docs/recovery/),
r(K) / r(T) at 1, 3, 10, 20 runs per level, mean over 3 replications: 0.70 / 0.83,
0.78 / 0.87, 0.80 / 0.91, 0.83 / 0.93; with the counts alone r(K) stays at
0.24–0.27 (sim-reps 6, one replication). The gain is at low K: at 20 runs the
RMSE of K is 0.05 for true K < 0.4 and 0.13–0.29 above, where the estimates lie
between 0.45 and 0.75 whatever the truth (model NOTES "Identifiability of K").

**Common random numbers.** The R simulation seeds of a level are fixed for a fit
(``SeedSequence([seed, crc32(level id)])``), and every candidate θ — and the
baseline — is simulated with the same seeds. The objective is then a deterministic
function of θ, differences between candidates are not swamped by seed noise, and a
simulated θ can be cached (:class:`SimBank`) and shared by every participant fitted
with the same seeds (recovery uses this).

**Optimiser.** θ lives on a lattice of step 1/40 (0.025) in [0, 1]²: the threshold
acts only through HL SoC, which moves in steps of 0.1 (eq. 7 as implemented), so a
finer step cannot be identified, and the lattice makes caching exact.
1. A 10 × 10 grid of cell midpoints (0.05, 0.15, …, 0.95) is evaluated in one batch.
   It gives the starting points and the uncertainty (below).
2. ``scipy.optimize.differential_evolution`` (``integrality`` on the lattice
   indices, ``vectorized=True`` with ``updating="deferred"`` so that a whole
   generation is simulated as one batch per level, ``polish=False`` — the objective
   is piecewise constant, a gradient polish would be meaningless) is started from
   each of the ``starts`` best distinct grid points (``x0``), each start with its
   own seed from the fit's SeedSequence.
3. The estimate is the best lattice point evaluated anywhere (grid or DE).

**Uncertainty.** The likelihood on the 10 × 10 grid, normalised under a flat prior,
is an approximate posterior: we report its mean, SD and the 2.5 % / 97.5 % points
of each marginal. (The objective is a step function, so a curvature-based standard
error would be undefined.) The SD cannot fall below ≈ 0.03 (a grid cell).

*Smoothed moments (``smooth``, the default; ``--no-smooth`` turns it off).* Each
grid cell has only R simulated runs per level, and where K leaves no trace in
behaviour (K above about 0.4, model NOTES "Identifiability of K") the differences
between cells' log-likelihoods are simulation noise, which grows with the number of
observed runs; the posterior then follows the noise. With ``smooth`` the grid's
simulated moments (per level: the counts' means and variances, the excursion's mean
and variance, weighted by the number of simulated values) are first averaged with
the neighbouring cells' by a separable [1, 2, 1] kernel, renormalised at the edges
(:func:`smooth_grid`): up to seven times the effective R (1 / Σw² for an inner
cell; fewer at the edges), for a blur of less than one cell (0.1) where an effect
changes fast. Only the posterior (mean, SD, interval) and the choice of the DE
starts use it; the best lattice point and its log-likelihood, AIC and BIC come from
the point's own simulations either way.

**Model comparison.** AIC = 2k − 2 ln L and BIC = k ln n − 2 ln L with k = 2 for the
full model and 0 for the baseline, n = number of observed counts.

Results go to the ``fit`` table (one row for the full model, one for the
baseline) and to ``--json``.
"""

from __future__ import annotations

import time
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, stats
from soclab.common.errors import BadInput

#: Statistics per run, in the order of the last axis of every stats array.
STATS: tuple[str, ...] = ("crashes", "strategy_changes")
#: The optional continuous statistic (``--stats counts+drift``).
DRIFT_STAT = "drift_excursion"
#: What ``--stats`` may name: the counts alone (default) or the counts and the drift response.
STATS_CHOICES: tuple[str, ...] = ("counts", "counts+drift")
#: Floor of the SD of the drift excursion's Gaussian (px); see the module docstring.
DRIFT_SD_FLOOR = 1.0
#: Log-density given to an observed excursion when no simulated run has one (5 floor SDs).
_DRIFT_MISSING_LOGPDF = float(stats.norm.logpdf(5.0) - np.log(DRIFT_SD_FLOOR))
#: Lattice: theta = index / LATTICE.
LATTICE = 40
#: Grid of cell midpoints (lattice indices 2, 6, …, 38 = 0.05, 0.15, …, 0.95).
GRID_INDEX = np.arange(2, LATTICE, 4)
METHOD = "synthetic-NB+DE(CRN)"
BASELINE = "baseline"


# ------------------------------------------------------------------- simulation
def crn_seeds(level_id: str, reps: int, seed: int) -> list[int]:
    """The R common-random-number seeds of a level for a fit with master ``seed``."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(level_id.encode())])
    return [int(s >> np.uint64(1)) for s in ss.generate_state(reps, np.uint64)]


def run_stats(inputs: np.ndarray, crashes: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(N, len(STATS)) counts from (N, ticks) inputs: crashes, strategy changes."""
    from soclab.analysis import measures

    changes = measures.count_strategy_changes(inputs, lengths=lengths)
    return np.stack([np.asarray(crashes, dtype=np.int64), changes], axis=1)


def run_drift(res: Any, level: Any) -> np.ndarray:
    """(N,) drift excursion per run of a :func:`model.agent.simulate` result (frames recorded).

    The mean over the level's drift zones of :func:`analysis.measures.drift_response`
    (every paper level has at most one zone); NaN for a level without drift.
    """
    from soclab.analysis import measures

    dr = measures.drift_response(
        np.stack(res.frames["x"]).T,
        np.stack(res.frames["y"]).T,
        level,
        crashed=np.stack(res.frames["crashed"]).T,
        lengths=res.ticks,
    )
    return _zone_mean(dr)


def _zone_mean(dr: np.ndarray) -> np.ndarray:
    if dr.shape[1] == 0:
        return np.full(dr.shape[0], np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(dr, axis=1)


def simulate_stats_task(
    task: tuple[str, list[tuple[float, float] | None], list[int]],
) -> tuple[np.ndarray, np.ndarray]:
    """One level, M parameter points × R seeds → (M, R, len(STATS)) counts and (M, R) drift.

    The drift excursion (:func:`run_drift`) is computed from the same runs whatever
    ``--stats`` says, so one bank serves both. ``None`` as a point is the baseline. A
    module-level function so that it can be shipped to worker processes and Dask workers.
    """
    from soclab.levels.registry import load_level
    from soclab.model.agent import simulate
    from soclab.model.params import ModelParams

    level_id, points, seeds = task
    level = load_level(level_id)
    params = []
    for p in points:
        pp = (
            ModelParams.baseline()
            if p is None
            else ModelParams.full(k=float(p[0]), threshold=float(p[1]))
        )
        params.extend([pp] * len(seeds))
    res = simulate(level, params, list(seeds) * len(points), record_frames=True)
    st = run_stats(res.frames["action"].T, res.crashes, res.ticks)
    dr = run_drift(res, level)
    return st.reshape(len(points), len(seeds), len(STATS)), dr.reshape(len(points), len(seeds))


def point_of(index: tuple[int, int] | None) -> tuple[float, float] | None:
    """Lattice index → (K, T); ``None`` (the baseline) stays ``None``."""
    return None if index is None else (index[0] / LATTICE, index[1] / LATTICE)


class SimBank:
    """Cache of simulated statistics per lattice point under fixed CRN seeds.

    ``stats(indices)`` returns (M, L, R, S) counts for lattice indices (or ``None`` for
    the baseline), ``drift(indices)`` the (M, L, R) drift excursions of the same runs,
    simulating the missing points as one batch per level (split into ``chunk`` points
    per task) on ``runner``.
    """

    def __init__(
        self,
        level_ids: Sequence[str],
        reps: int,
        seed: int,
        runner: Any = None,
        chunk: int = 96,
    ) -> None:
        if reps < 1:
            raise BadInput(f"--sim-reps {reps}: must be >= 1")
        self.level_ids = list(level_ids)
        self.reps = int(reps)
        self.seed = int(seed)
        self.seeds = {lv: crn_seeds(lv, reps, seed) for lv in self.level_ids}
        self.runner = runner
        self.chunk = chunk
        self._cache: dict[tuple[int, int] | None, np.ndarray] = {}
        self._drift: dict[tuple[int, int] | None, np.ndarray] = {}
        self.n_simulated_runs = 0
        self.sim_seconds = 0.0

    def __len__(self) -> int:
        return len(self._cache)

    def ensure(self, indices: Sequence[tuple[int, int] | None]) -> None:
        missing = list(dict.fromkeys(i for i in indices if i not in self._cache))
        if not missing:
            return
        t0 = time.perf_counter()
        tasks, where = [], []
        for li, lv in enumerate(self.level_ids):
            for a in range(0, len(missing), self.chunk):
                part = missing[a : a + self.chunk]
                tasks.append((lv, [point_of(i) for i in part], self.seeds[lv]))
                where.append((li, a, len(part)))
        if self.runner is None:
            results = [simulate_stats_task(t) for t in tasks]
        else:
            results = self.runner.map(simulate_stats_task, tasks)
        out = np.zeros((len(missing), len(self.level_ids), self.reps, len(STATS)), dtype=np.int64)
        drift = np.full((len(missing), len(self.level_ids), self.reps), np.nan)
        for (li, a, n), (st, dr) in zip(where, results, strict=True):
            out[a : a + n, li] = st
            drift[a : a + n, li] = dr
        for j, idx in enumerate(missing):
            self._cache[idx] = out[j]
            self._drift[idx] = drift[j]
        self.n_simulated_runs += len(missing) * len(self.level_ids) * self.reps
        self.sim_seconds += time.perf_counter() - t0

    def precompute_lattice(self) -> None:
        """Simulate every lattice point (and the baseline) in large batches.

        Worth it when many participants are fitted with one bank (recovery): each
        fit is then a lookup, and the batches are large enough to run at full speed.
        """
        pts: list[tuple[int, int] | None] = [
            (a, b) for a in range(LATTICE + 1) for b in range(LATTICE + 1)
        ]
        self.ensure([*pts, None])

    def stats(self, indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        self.ensure(indices)
        return np.stack([self._cache[i] for i in indices])

    def drift(self, indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        """(M, L, R) drift excursions (px; NaN on levels without drift) of the cached runs."""
        self.ensure(indices)
        return np.stack([self._drift[i] for i in indices])


# ------------------------------------------------------------------- likelihood
@dataclass
class Observed:
    """A participant's data: ``counts[level_id]`` is (n_runs, len(STATS)),
    ``drift[level_id]`` the (n_runs,) drift excursions of the same runs (NaN: none)."""

    participant: str
    counts: dict[str, np.ndarray]
    run_ids: list[int] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    drift: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_counts(self) -> int:
        return int(sum(c.size for c in self.counts.values()))

    @property
    def n_drift(self) -> int:
        """Finite drift excursions (what the drift term scores)."""
        return int(sum(np.isfinite(d).sum() for d in self.drift.values()))

    @property
    def level_ids(self) -> list[str]:
        return list(self.counts)


def count_moments(sims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance (ddof 1) over the R runs of (M, L, R, S) simulated counts: (M, L, S) each."""
    r = sims.shape[2]
    mu = sims.mean(axis=2)
    var = sims.var(axis=2, ddof=1) if r > 1 else np.zeros_like(mu)
    return mu, var


def count_loglik(
    observed: Observed, level_ids: Sequence[str], mu: np.ndarray, var: np.ndarray, reps: int
) -> np.ndarray:
    """Negative-binomial log-likelihood of the observed counts given (M, L, S) moments.

    The mean is floored at 0.5 / ``reps`` and the variance at the mean (a Poisson),
    see the module docstring; returns (M,).
    """
    m = mu.shape[0]
    mu = np.maximum(mu, 0.5 / reps)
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


def synthetic_loglik(observed: Observed, level_ids: Sequence[str], sims: np.ndarray) -> np.ndarray:
    """Synthetic log-likelihood of ``observed`` for each of M candidates.

    ``sims`` is (M, L, R, S) simulated counts in ``level_ids`` order; returns (M,).
    Negative binomial by moments, variance floored at the mean (Poisson) and the
    mean floored at 0.5 / R (see the module docstring).
    """
    return count_loglik(observed, level_ids, *count_moments(sims), reps=sims.shape[2])


def drift_moments(sims: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, SD (ddof 1; 0 with fewer than 2 values) and number of the finite values of
    (M, L, R) simulated excursions: (M, L) each."""
    fin = np.isfinite(sims)
    nfin = fin.sum(axis=2)
    z = np.where(fin, sims, 0.0)
    mu = z.sum(axis=2) / np.maximum(nfin, 1)
    ss = np.where(fin, (sims - mu[..., None]) ** 2, 0.0).sum(axis=2)
    sd = np.where(nfin > 1, np.sqrt(ss / np.maximum(nfin - 1, 1)), 0.0)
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


def drift_loglik(observed: Observed, level_ids: Sequence[str], sims: np.ndarray) -> np.ndarray:
    """Gaussian synthetic log-likelihood of the drift excursions for each of M candidates.

    ``sims`` is (M, L, R) simulated excursions in ``level_ids`` order (NaN: none); returns
    (M,). Per level, the finite simulated values give a mean and an SD (ddof 1), the SD
    floored at :data:`DRIFT_SD_FLOOR`; every finite observed excursion is scored by that
    normal. A candidate with no finite simulated value on a level scores each observed
    value as :data:`_DRIFT_MISSING_LOGPDF` (5 floor SDs away).
    """
    return drift_loglik_from_moments(observed, level_ids, *drift_moments(sims))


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


# ----------------------------------------------------------------------- fitting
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
        for name in ("sim_reps", "starts", "popsize", "maxiter"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise BadInput(f"fit setting {name}: must be a whole number >= 1, got {v!r}")
        if not isinstance(self.smooth, bool):
            raise BadInput(f"fit setting smooth: must be true or false, got {self.smooth!r}")
        if self.stats not in STATS_CHOICES:
            raise BadInput(f"--stats {self.stats!r}: must be one of {', '.join(STATS_CHOICES)}")
        return self

    @property
    def use_drift(self) -> bool:
        return self.stats == "counts+drift"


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
    mu, var = count_moments(counts)
    shape = mu.shape
    mu = smooth_grid(mu.reshape(g, g, *shape[1:])).reshape(shape)
    var = smooth_grid(var.reshape(g, g, *shape[1:])).reshape(shape)
    ll = count_loglik(observed, bank.level_ids, mu, var, reps=counts.shape[2])
    if use_drift:
        dmu, dsd, nfin = drift_moments(bank.drift(grid))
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

    def total_loglik(indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        ll = synthetic_loglik(observed, bank.level_ids, bank.stats(indices))
        if s.use_drift:
            ll = ll + drift_loglik(observed, bank.level_ids, bank.drift(indices))
        return ll

    def loglik_of(indices: list[tuple[int, int]]) -> np.ndarray:
        todo = [i for i in dict.fromkeys(indices) if i not in evaluated]
        if todo:
            ll = total_loglik(todo)
            evaluated.update(zip(todo, ll.tolist(), strict=True))
        return np.array([evaluated[i] for i in indices])

    # 1. the grid: starting points and the approximate posterior
    grid = _grid_indices()
    ll_grid = loglik_of(grid)
    if s.smooth:
        ll_grid = _smoothed_grid_loglik(observed, bank, grid, s.use_drift)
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

    def objective(x: np.ndarray) -> np.ndarray:
        xx = np.atleast_2d(np.asarray(x).T) if np.ndim(x) == 2 else np.atleast_2d(x)
        idx = [(int(round(a)), int(round(b))) for a, b in xx]
        return -loglik_of(idx)

    for start, child in zip(start_points, ss.spawn(len(start_points)), strict=True):
        res = optimize.differential_evolution(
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
    n = observed.n_counts + n_drift
    return FitResult(
        participant=observed.participant,
        k=float(k_hat),
        threshold=float(t_hat),
        loglik=float(best_ll),
        aic=4.0 - 2.0 * best_ll,
        bic=2.0 * float(np.log(max(n, 1))) - 2.0 * best_ll,
        uncertainty=uncertainty,
        baseline_loglik=base_ll,
        baseline_aic=-2.0 * base_ll,
        baseline_bic=-2.0 * base_ll,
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
    )


# ---------------------------------------------------------------- participant data
def observed_from_db(participant: str, db: Any = None) -> Observed:
    """A participant's per-level counts from the database (see the module docstring)."""
    from soclab.analysis import measures
    from soclab.data import read
    from soclab.data.recorder import validate_participant_code
    from soclab.levels.registry import PRACTICE_LEVEL, bundled_levels, resolve_id

    code = validate_participant_code(participant)
    sess = read.sessions(db)
    mine = sess[sess["participant_code"] == code] if len(sess) else sess
    if mine.empty:
        raise BadInput(f"participant {code!r} has no sessions in the database")
    runs = read.runs(db, session_id=[int(i) for i in mine["id"]])
    runs = runs[runs["status"] == "completed"]
    counts: dict[str, list[np.ndarray]] = {}
    drift: dict[str, list[float]] = {}
    used, skipped = [], []
    levels = bundled_levels()
    fr_all = read.frames([int(r) for r in runs["id"]], db) if len(runs) else None
    for _, run in runs.iterrows():
        rid = int(run["id"])
        lid = resolve_id(str(run["level_id"]))
        if lid is None or lid == PRACTICE_LEVEL:
            skipped.append(
                f"run {rid}: level {run['level_id']} is {'practice' if lid else 'not bundled'}"
            )
            continue
        if levels[lid].content_hash != run["level_hash"]:
            skipped.append(f"run {rid}: level {lid} was changed since it was played (hash differs)")
            continue
        fr = fr_all[fr_all["run_id"] == rid]
        if fr.empty:
            skipped.append(f"run {rid}: no frames")
            continue
        m = measures.run_measures(fr)
        counts.setdefault(lid, []).append(
            np.array([m["crashes"], m["strategy_changes"]], dtype=np.int64)
        )
        dr = measures.drift_response_frames(fr, levels[lid])
        drift.setdefault(lid, []).append(float(_zone_mean(dr[None, :])[0]))
        used.append(rid)
    order = [lv for lv in levels if lv in counts]
    return Observed(
        participant=code,
        counts={lv: np.stack(counts[lv]) for lv in order},
        run_ids=used,
        skipped=skipped,
        drift={lv: np.array(drift[lv], dtype=float) for lv in order},
    )


def fit_participant(
    participant: str,
    db: Any = None,
    settings: FitSettings | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    record: bool = True,
) -> dict[str, Any]:
    """Fit one participant from the database; store both models in the ``fit`` table."""
    from soclab.analysis.scaleout import TaskRunner

    s = (settings or FitSettings()).validated()
    observed = observed_from_db(participant, db)
    if not observed.counts:
        raise BadInput(
            f"participant {participant!r}: no completed runs of bundled levels to fit"
            + (f" ({'; '.join(observed.skipped)})" if observed.skipped else "")
        )
    with TaskRunner(scheduler, workers) as runner:
        bank = SimBank(observed.level_ids, s.sim_reps, s.seed, runner)
        result = fit_observed(observed, bank, s)
        backend = runner.backend
    doc = result.as_dict()
    doc["backend"] = backend
    doc["method"] = METHOD
    if record:
        doc["fit_ids"] = record_fit_result(result, db)
    from soclab.data.provenance import software_version

    doc["software_version"] = software_version()
    return doc


def record_fit_result(result: FitResult, db: Any = None) -> dict[str, int]:
    """Store the full-model fit and the baseline's score as two ``fit`` rows."""
    from soclab.data.recorder import Recorder

    drift_used = result.settings.get("stats") == "counts+drift"
    config = {
        "settings": result.settings,
        "levels": result.level_ids,
        "stats": list(STATS) + ([DRIFT_STAT] if drift_used else []),
        "likelihood": "negative binomial by moments, var >= mean, mean >= 0.5/R"
        + (
            f"; drift excursion: normal by moments, SD >= {DRIFT_SD_FLOOR} px" if drift_used else ""
        ),
        "lattice": LATTICE,
    }
    with Recorder(db) as rec:
        full_id = rec.record_fit(
            result.participant,
            "full",
            METHOD,
            params={"k": result.k, "threshold": result.threshold},
            uncertainty=result.uncertainty | {"starts": result.starts},
            objective=-result.loglik,
            loglik=result.loglik,
            aic=result.aic,
            bic=result.bic,
            n_simulations=result.n_simulated_runs,
            run_ids=result.run_ids,
            config=config,
        )
        base_id = rec.record_fit(
            result.participant,
            BASELINE,
            METHOD,
            params={"k": "dynamic", "threshold": None},
            uncertainty=None,
            objective=-result.baseline_loglik,
            loglik=result.baseline_loglik,
            aic=result.baseline_aic,
            bic=result.baseline_bic,
            n_simulations=result.settings["sim_reps"] * len(result.level_ids),
            run_ids=result.run_ids,
            config=config,
        )
    return {"full": full_id, "baseline": base_id}


def participant_seeds(name: str, level_id: str, reps: int, seed: int) -> list[int]:
    """Run seeds of a synthetic participant: ``SeedSequence([seed, crc32(name), crc32(level), 7])``.

    They never coincide with a fit's CRN seeds (:func:`crn_seeds`), so a fit does not
    meet the very realisations that made the data.
    """
    ss = np.random.SeedSequence(
        [int(seed), zlib.crc32(name.encode()), zlib.crc32(level_id.encode()), 7]
    )
    return [int(x >> np.uint64(1)) for x in ss.generate_state(reps, np.uint64)]


def synthetic_batch(
    names: Sequence[str],
    params: Sequence[Any],
    level_ids: Sequence[str],
    reps: int,
    seed: int,
    runner: Any = None,
) -> list[Observed]:
    """Counts of synthetic participants (``params``: ModelParams each) on ``reps`` runs per level.

    All participants of a level run as one batch (agents are batch-invariant, so
    this equals simulating each alone).
    """
    tasks = []
    for lv in level_ids:
        seeds, plist = [], []
        for name, p in zip(names, params, strict=True):
            seeds += participant_seeds(name, lv, reps, seed)
            plist += [p] * reps
        tasks.append((lv, plist, seeds))
    results = (
        runner.map(_synthetic_task, tasks)
        if runner is not None
        else [_synthetic_task(t) for t in tasks]
    )
    out = []
    for i, name in enumerate(names):
        sl = slice(i * reps, (i + 1) * reps)
        counts = {lv: st[sl] for lv, (st, _) in zip(level_ids, results, strict=True)}
        drift = {lv: dr[sl] for lv, (_, dr) in zip(level_ids, results, strict=True)}
        out.append(Observed(participant=name, counts=counts, drift=drift))
    return out


def _synthetic_task(task: tuple[str, list[Any], list[int]]) -> tuple[np.ndarray, np.ndarray]:
    from soclab.levels.registry import load_level
    from soclab.model.agent import simulate

    lv, plist, seeds = task
    level = load_level(lv)
    res = simulate(level, plist, seeds, record_frames=True)
    return run_stats(res.frames["action"].T, res.crashes, res.ticks), run_drift(res, level)


def synthetic_observed(
    name: str, params: Any, level_ids: Sequence[str], reps: int, seed: int
) -> Observed:
    """One synthetic participant (see :func:`synthetic_batch`)."""
    return synthetic_batch([name], [params], level_ids, reps, seed)[0]
