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
model is nearly deterministic on most levels (no sensor or motor noise; model
NOTES "Known limits"):

* v is floored at μ (a Poisson): counts of a person are at least equidispersed, and
  a simulator with zero variance would otherwise give a likelihood of 0 to any
  count it does not reproduce exactly;
* μ is floored at 0.5 / R (half a count in R runs), so a count the model never
  produced in R runs is unlikely but not impossible.

Statistics and levels are treated as independent given θ; the log-likelihood is
the sum over observed runs. This is Wood's (2010) synthetic likelihood with a
count distribution instead of a Gaussian.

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

**Model comparison.** AIC = 2k − 2 ln L and BIC = k ln n − 2 ln L with k = 2 for the
full model and 0 for the baseline, n = number of observed counts.

Results go to the ``fit`` table (one row for the full model, one for the
baseline) and to ``--json``.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, stats

from levels.errors import BadInput

#: Statistics per run, in the order of the last axis of every stats array.
STATS: tuple[str, ...] = ("crashes", "strategy_changes")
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
    from analysis import measures

    changes = measures.count_strategy_changes(inputs, lengths=lengths)
    return np.stack([np.asarray(crashes, dtype=np.int64), changes], axis=1)


def simulate_stats_task(
    task: tuple[str, list[tuple[float, float] | None], list[int]],
) -> np.ndarray:
    """One level, M parameter points × R seeds → (M, R, len(STATS)) counts.

    ``None`` as a point is the baseline. A module-level function so that it can be
    shipped to worker processes and Dask workers.
    """
    from levels.registry import load_level
    from model.agent import simulate
    from model.params import ModelParams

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
    return st.reshape(len(points), len(seeds), len(STATS))


def point_of(index: tuple[int, int] | None) -> tuple[float, float] | None:
    """Lattice index → (K, T); ``None`` (the baseline) stays ``None``."""
    return None if index is None else (index[0] / LATTICE, index[1] / LATTICE)


class SimBank:
    """Cache of simulated counts per lattice point under fixed CRN seeds.

    ``stats(indices)`` returns (M, L, R, S) counts for lattice indices (or ``None`` for
    the baseline), simulating the missing ones as one batch per level (split into
    ``chunk`` points per task) on ``runner``.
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
        for (li, a, n), res in zip(where, results, strict=True):
            out[a : a + n, li] = res
        for j, idx in enumerate(missing):
            self._cache[idx] = out[j]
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


# ------------------------------------------------------------------- likelihood
@dataclass
class Observed:
    """A participant's counts: ``counts[level_id]`` is (n_runs, len(STATS))."""

    participant: str
    counts: dict[str, np.ndarray]
    run_ids: list[int] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    @property
    def n_counts(self) -> int:
        return int(sum(c.size for c in self.counts.values()))

    @property
    def level_ids(self) -> list[str]:
        return list(self.counts)


def synthetic_loglik(observed: Observed, level_ids: Sequence[str], sims: np.ndarray) -> np.ndarray:
    """Synthetic log-likelihood of ``observed`` for each of M candidates.

    ``sims`` is (M, L, R, S) simulated counts in ``level_ids`` order; returns (M,).
    Negative binomial by moments, variance floored at the mean (Poisson) and the
    mean floored at 0.5 / R (see the module docstring).
    """
    m, _, r, _ = sims.shape
    mu = sims.mean(axis=2)  # (M, L, S)
    var = sims.var(axis=2, ddof=1) if r > 1 else np.zeros_like(mu)
    mu = np.maximum(mu, 0.5 / r)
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


# ----------------------------------------------------------------------- fitting
@dataclass
class FitSettings:
    """Knobs of one fit; defaults are the ones ``soclab fit`` uses."""

    sim_reps: int = 10
    seed: int = 20210
    starts: int = 2
    popsize: int = 6
    maxiter: int = 8

    def validated(self) -> FitSettings:
        for name in ("sim_reps", "starts", "popsize", "maxiter"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise BadInput(f"fit setting {name}: must be a whole number >= 1, got {v!r}")
        return self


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

    def loglik_of(indices: list[tuple[int, int]]) -> np.ndarray:
        todo = [i for i in dict.fromkeys(indices) if i not in evaluated]
        if todo:
            ll = synthetic_loglik(observed, bank.level_ids, bank.stats(todo))
            evaluated.update(zip(todo, ll.tolist(), strict=True))
        return np.array([evaluated[i] for i in indices])

    # 1. the grid: starting points and the approximate posterior
    grid = _grid_indices()
    ll_grid = loglik_of(grid)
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
    base_ll = float(synthetic_loglik(observed, bank.level_ids, bank.stats([None]))[0])
    n = observed.n_counts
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
        n_counts=n,
        n_evaluations=len(evaluated),
        n_simulated_runs=bank.n_simulated_runs - runs0,
        seconds=time.perf_counter() - t0,
        starts=start_info,
        level_ids=observed.level_ids,
        settings=asdict(s),
        run_ids=list(observed.run_ids),
        skipped=list(observed.skipped),
    )


# ---------------------------------------------------------------- participant data
def observed_from_db(participant: str, db: Any = None) -> Observed:
    """A participant's per-level counts from the database (see the module docstring)."""
    from analysis import measures
    from data import read
    from data.recorder import validate_participant_code
    from levels.registry import PRACTICE_LEVEL, bundled_levels, resolve_id

    code = validate_participant_code(participant)
    sess = read.sessions(db)
    mine = sess[sess["participant_code"] == code] if len(sess) else sess
    if mine.empty:
        raise BadInput(f"participant {code!r} has no sessions in the database")
    runs = read.runs(db, session_id=[int(i) for i in mine["id"]])
    runs = runs[runs["status"] == "completed"]
    counts: dict[str, list[np.ndarray]] = {}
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
        used.append(rid)
    order = [lv for lv in levels if lv in counts]
    return Observed(
        participant=code,
        counts={lv: np.stack(counts[lv]) for lv in order},
        run_ids=used,
        skipped=skipped,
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
    from analysis.scaleout import TaskRunner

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
    from data.provenance import software_version

    doc["software_version"] = software_version()
    return doc


def record_fit_result(result: FitResult, db: Any = None) -> dict[str, int]:
    """Store the full-model fit and the baseline's score as two ``fit`` rows."""
    from data.recorder import Recorder

    config = {
        "settings": result.settings,
        "levels": result.level_ids,
        "stats": list(STATS),
        "likelihood": "negative binomial by moments, var >= mean, mean >= 0.5/R",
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
        counts = {
            lv: res[i * reps : (i + 1) * reps] for lv, res in zip(level_ids, results, strict=True)
        }
        out.append(Observed(participant=name, counts=counts))
    return out


def _synthetic_task(task: tuple[str, list[Any], list[int]]) -> np.ndarray:
    from levels.registry import load_level
    from model.agent import simulate

    lv, plist, seeds = task
    res = simulate(load_level(lv), plist, seeds, record_frames=True)
    return run_stats(res.frames["action"].T, res.crashes, res.ticks)


def synthetic_observed(
    name: str, params: Any, level_ids: Sequence[str], reps: int, seed: int
) -> Observed:
    """One synthetic participant (see :func:`synthetic_batch`)."""
    return synthetic_batch([name], [params], level_ids, reps, seed)[0]
