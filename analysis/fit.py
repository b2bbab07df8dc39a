"""Per-participant fit of K and the CCL threshold by simulation (docs/design.md §7).

The full model (CCL + SCL) with fixed K ∈ [0, 1] and CCL threshold T ∈ [0, 1] is
fitted to a participant's per-level statistics; the competitor is the baseline (SCL
only, dynamic K, no CCL), which has no free parameter. The fit is in four parts, each
its own module, re-exported here as the one public surface:

* :mod:`analysis.fit_bank`: the simulation bank (common random numbers, the lattice,
  synthetic participants for recovery);
* :mod:`analysis.fit_likelihood`: the synthetic likelihood from simulated moments;
* :mod:`analysis.fit_optimise`: the grid, differential evolution, the posterior, AIC/BIC;
* :mod:`analysis.fit_io`: a participant's data from the database, results to ``fit``.

What the statistics measure about K and how well the fit recovers known parameters
(the measured numbers): docs/recovery/.
"""

from __future__ import annotations

from soclab.analysis.fit_bank import (
    BASELINE,
    DRIFT_SD_FLOOR,
    DRIFT_STAT,
    GRID_INDEX,
    LATTICE,
    METHOD,
    STATS,
    STATS_CHOICES,
    Observed,
    SimBank,
    crn_seeds,
    participant_seeds,
    point_of,
    run_drift,
    run_stats,
    simulate_stats_task,
    synthetic_batch,
    synthetic_observed,
)
from soclab.analysis.fit_io import fit_participant, observed_from_db, record_fit_result
from soclab.analysis.fit_likelihood import (
    count_loglik,
    count_moments,
    drift_loglik,
    drift_loglik_from_moments,
    drift_moments,
    smooth_grid,
    synthetic_loglik,
)
from soclab.analysis.fit_optimise import FitResult, FitSettings, fit_observed

__all__ = [
    "BASELINE",
    "DRIFT_SD_FLOOR",
    "DRIFT_STAT",
    "GRID_INDEX",
    "LATTICE",
    "METHOD",
    "STATS",
    "STATS_CHOICES",
    "FitResult",
    "FitSettings",
    "Observed",
    "SimBank",
    "count_loglik",
    "count_moments",
    "crn_seeds",
    "drift_loglik",
    "drift_loglik_from_moments",
    "drift_moments",
    "fit_observed",
    "fit_participant",
    "observed_from_db",
    "participant_seeds",
    "point_of",
    "record_fit_result",
    "run_drift",
    "run_stats",
    "simulate_stats_task",
    "smooth_grid",
    "synthetic_batch",
    "synthetic_observed",
    "synthetic_loglik",
]
