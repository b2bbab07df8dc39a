"""``bench_fit`` for ``soclab bench``: wall time of per-participant fits (docs/design.md §9: < 3 min on 2 cores).

A synthetic participant (K = 0.3, threshold = 0.8, one run per paper level, not the
defaults) is fitted with the default settings of ``soclab fit`` on 2 local worker
processes, from an empty simulation bank — what ``soclab fit`` costs for the first
participant of a protocol. Then a second synthetic participant (K = 0.7, threshold =
0.3) is fitted with the same bank store (in memory here, on disk for ``soclab fit``):
what each further participant of that protocol costs, the simulations its own search
adds. A benchmark, not a timed test.
"""

from __future__ import annotations

import time


def bench_fit(workers: int = 2, stats: str = "counts") -> dict:
    """Time a first fit (grid + DE starts + baseline) and a second one on the same bank.

    ``stats`` as ``soclab fit --stats`` (the simulations, and so the cost, are the same).
    """
    from soclab.analysis.fit.bank import SimBank
    from soclab.analysis.fit.bank_store import BankStore
    from soclab.analysis.fit.optimise import FitSettings, fit_observed
    from soclab.analysis.fit.synthetic import synthetic_observed
    from soclab.analysis.scaleout import TaskRunner
    from soclab.levels.registry import PAPER_LEVELS
    from soclab.model.params import ModelParams

    settings = FitSettings(stats=stats)
    first = synthetic_observed("bench", ModelParams.full(k=0.3, threshold=0.8), PAPER_LEVELS, 1, 11)
    second = synthetic_observed(
        "bench2", ModelParams.full(k=0.7, threshold=0.3), PAPER_LEVELS, 1, 11
    )
    store = BankStore(None)
    out = {}
    with TaskRunner(None, workers) as runner:
        for name, obs in (("one_participant", first), ("second_participant", second)):
            t0 = time.perf_counter()
            bank = SimBank(PAPER_LEVELS, settings.sim_reps, settings.seed, runner, store=store)
            res = fit_observed(obs, bank, settings)
            bank.save()
            out[name] = (time.perf_counter() - t0, res)
    seconds, res = out["one_participant"]
    seconds2, res2 = out["second_participant"]
    return {
        "fit_seconds_one_participant": round(seconds, 2),
        "fit_seconds_second_participant": round(seconds2, 2),
        "fit_workers": workers,
        "fit_stats": stats,
        "fit_simulated_runs": res.n_simulated_runs,
        "fit_simulated_runs_second": res2.n_simulated_runs,
        "fit_lattice_points": res.n_evaluations,
        "fit_target_seconds": 180,
    }


def bench_fit_study(workers: int = 2) -> dict:
    """First fit of a participant of the factorial study (36 runs on 33 trial levels)
    against the first fit of a participant with as many runs on the six paper levels.

    Both synthetic (K = 0.3, threshold = 0.8), both with the default settings of
    ``soclab fit`` from an empty bank on ``workers`` local processes. Wall time and CPU
    time (this process and its workers), simulated runs and runs per candidate, and the
    ratio of CPU per simulated run (the two searches visit different numbers of lattice
    points). The target: the study's fit takes no longer than the paper levels' fit.
    """
    import resource

    from soclab.analysis.fit.bank_store import BankStore
    from soclab.analysis.fit.io import fit_with_bank
    from soclab.analysis.fit.optimise import FitSettings
    from soclab.analysis.fit.synthetic import study_participant, synthetic_observed
    from soclab.analysis.scaleout import TaskRunner
    from soclab.levels.registry import PAPER_LEVELS
    from soclab.model.params import ModelParams

    params = ModelParams.full(k=0.3, threshold=0.8)
    study = study_participant("bench-study", params, "factorial", "B01", 11)
    paper = synthetic_observed("bench-paper", params, PAPER_LEVELS, 6, 11)
    out: dict = {}
    for name, obs in (("factorial", study), ("paper", paper)):
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu0 = time.process_time() + children.ru_utime + children.ru_stime
        t0 = time.perf_counter()
        with TaskRunner(None, workers) as runner:
            res, bank = fit_with_bank(obs, FitSettings(), runner, BankStore(None))
        seconds = time.perf_counter() - t0
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = time.process_time() + children.ru_utime + children.ru_stime - cpu0
        out |= {
            f"fit_study_{name}_seconds": round(seconds, 2),
            f"fit_study_{name}_cpu_seconds": round(cpu, 2),
            f"fit_study_{name}_runs": int(sum(obs.runs.values())),
            f"fit_study_{name}_levels": len(obs.level_ids),
            f"fit_study_{name}_simulated_runs": res.n_simulated_runs,
            f"fit_study_{name}_lattice_points": len(bank),
            f"fit_study_{name}_runs_per_candidate": res.runs_per_candidate,
        }
    out["fit_study_seconds_ratio"] = round(
        out["fit_study_factorial_seconds"] / out["fit_study_paper_seconds"], 3
    )
    out["fit_study_target_ratio"] = 1.0
    # the CPU per simulated run: the searches visit different numbers of points
    per_run = {
        n: out[f"fit_study_{n}_cpu_seconds"] / max(out[f"fit_study_{n}_simulated_runs"], 1)
        for n in ("factorial", "paper")
    }
    out["fit_study_cpu_per_simulated_run_ratio"] = round(per_run["factorial"] / per_run["paper"], 3)
    return out


def bench_fit_ratings(workers: int = 2) -> dict:
    """First fit with ratings (``--stats counts+ratings``) of a participant of the
    factorial study: 36 trials, one rating after each, from an empty bank on ``workers``
    local processes. Synthetic (K = 0.3, threshold = 0.8), rating as the ratings
    recovery's participant at the middle of its design (:mod:`analysis.recover.ratings`).
    The target: at most 60 s.
    """
    import resource

    import numpy as np
    from soclab.analysis.fit.bank_store import BankStore
    from soclab.analysis.fit.io import fit_with_bank
    from soclab.analysis.fit.optimise import FitSettings
    from soclab.analysis.fit.synthetic import study_participant
    from soclab.analysis.recover.ratings import give_ratings
    from soclab.analysis.scaleout import TaskRunner
    from soclab.model.params import ModelParams

    study = study_participant(
        "bench-ratings", ModelParams.full(k=0.3, threshold=0.8), "factorial", "B01", 11
    )
    give_ratings([study], np.full((1, 3), 0.5), 3)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu0 = time.process_time() + children.ru_utime + children.ru_stime
    t0 = time.perf_counter()
    with TaskRunner(None, workers) as runner:
        res, _bank = fit_with_bank(
            study, FitSettings(stats="counts+ratings"), runner, BankStore(None)
        )
    seconds = time.perf_counter() - t0
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = time.process_time() + children.ru_utime + children.ru_stime - cpu0
    return {
        "fit_ratings_seconds": round(seconds, 2),
        "fit_ratings_cpu_seconds": round(cpu, 2),
        "fit_ratings_runs": int(sum(study.runs.values())),
        "fit_ratings_ratings": int(study.n_ratings),
        "fit_ratings_simulated_runs": res.n_simulated_runs,
        "fit_ratings_target_seconds": 60,
    }
