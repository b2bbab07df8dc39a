"""``bench_fit`` for ``soclab bench``: wall time of one per-participant fit (docs/design.md §9: < 3 min on 2 cores).

A synthetic participant (K = 0.3, threshold = 0.8, one run per paper level, not the
defaults) is fitted with the default settings of ``soclab fit`` on 2 local worker
processes, from an empty simulation bank — what ``soclab fit`` costs for a real
participant. A benchmark, not a timed test.
"""

from __future__ import annotations

import time


def bench_fit(workers: int = 2, stats: str = "counts") -> dict:
    """Time one full fit (grid + DE starts + baseline) of a synthetic participant.

    ``stats`` as ``soclab fit --stats`` (the simulations, and so the cost, are the same).
    """
    from soclab.analysis.fit.bank import SimBank, synthetic_observed
    from soclab.analysis.fit.optimise import FitSettings, fit_observed
    from soclab.analysis.scaleout import TaskRunner
    from soclab.levels.registry import PAPER_LEVELS
    from soclab.model.params import ModelParams

    settings = FitSettings(stats=stats)
    obs = synthetic_observed("bench", ModelParams.full(k=0.3, threshold=0.8), PAPER_LEVELS, 1, 11)
    t0 = time.perf_counter()
    with TaskRunner(None, workers) as runner:
        bank = SimBank(PAPER_LEVELS, settings.sim_reps, settings.seed, runner)
        res = fit_observed(obs, bank, settings)
    seconds = time.perf_counter() - t0
    return {
        "fit_seconds_one_participant": round(seconds, 2),
        "fit_workers": workers,
        "fit_stats": stats,
        "fit_simulated_runs": res.n_simulated_runs,
        "fit_lattice_points": res.n_evaluations,
        "fit_target_seconds": 180,
    }
