"""``soclab fit`` (docs/design.md §7, §8), and the options it shares with ``soclab recover``
(:mod:`soclab.cli.recover`).

    soclab fit PARTICIPANT [--sim-reps R] [--starts N] [--seed S] [--stats counts|counts+drift|counts+ratings] [--no-smooth]
               [--workers N | --dask [--workers N] | --scheduler ADDRESS] [--no-record] [--include-pilot] [--json] [--db URL]
    soclab recover [--n N] [--reps R[,R...]] [--levels L[,L...]] [--replications N]
               [--n-baseline M] [--study FILE] [--sim-reps R] [--out DIR] [--stats counts|counts+drift|counts+ratings] [--no-smooth]
               [--workers N | --dask | --scheduler ADDRESS] [--json]

``fit`` estimates fixed K and the CCL threshold for one participant from per-level
crash and strategy-change counts (``--stats counts+drift``: and the peak drift
excursion after each drift onset, which carries K; synthetic likelihood, common random numbers,
differential evolution on a 0.025 lattice from several starts; see
:mod:`analysis.fit`), scores the baseline as the competitor and stores both in the
``fit`` table. ``recover`` runs the same pipeline on synthetic participants with
known parameters (see :mod:`analysis.recover`).

``--dask`` starts a ``distributed.LocalCluster``; ``--scheduler ADDRESS`` uses a
running cluster; otherwise ``--workers N`` local processes (default 2 for fit,
serial with 1). Same seeds give the same numbers on every backend.
"""

from __future__ import annotations

import argparse
from typing import Any

from soclab.common.cliutil import (
    add_db_argument,
    positive_int,
    print_json,
    seed_int,
)

#: Upper bounds of the counts: far beyond any useful setting (the defaults are
#: single digits), low enough that a typo cannot start a computation of years.
MAX_REPS = 1000  # runs per level and candidate, runs per level of a synthetic participant
MAX_OPTIMISER = 1000  # starts, population multiplier, generations
MAX_WORKERS = 512


def backend_args(p: argparse.ArgumentParser, default_workers: int | None) -> None:
    p.add_argument(
        "--workers",
        type=positive_int("--workers", MAX_WORKERS),
        default=default_workers,
        help=f"worker processes (1..{MAX_WORKERS})",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--dask", action="store_true", help="run on a new distributed.LocalCluster")
    g.add_argument(
        "--scheduler", metavar="ADDRESS", default=None, help="run on this Dask scheduler"
    )


def scheduler_address(args: argparse.Namespace) -> str | None:
    if args.scheduler:
        return args.scheduler
    return "local" if args.dask else None


def add_parser(subparsers: Any) -> None:
    """Register ``fit``."""
    p = subparsers.add_parser(
        "fit",
        help="fit K and the CCL threshold to one participant (baseline as competitor)",
        description="Simulation-based fit of the SoC model to one participant's crash and "
        "strategy-change counts per level.",
    )
    p.add_argument("participant", metavar="PARTICIPANT", help="participant code")
    fit_args(p)
    p.add_argument("--no-record", action="store_true", help="do not store the fit in the database")
    p.add_argument(
        "--include-pilot",
        action="store_true",
        help="also fit the participant's pilot sessions (play --pilot), left out by default",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document")
    backend_args(p, 2)
    add_db_argument(p)
    p.set_defaults(func=fit_handler)


def fit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sim-reps",
        type=positive_int("--sim-reps", MAX_REPS),
        default=10,
        help="simulated runs per level and candidate (10)",
    )
    p.add_argument(
        "--starts",
        type=positive_int("--starts", MAX_OPTIMISER),
        default=2,
        help="optimiser starts (2)",
    )
    p.add_argument(
        "--popsize",
        type=positive_int("--popsize", MAX_OPTIMISER),
        default=6,
        help="DE population multiplier (6)",
    )
    p.add_argument(
        "--maxiter",
        type=positive_int("--maxiter", MAX_OPTIMISER),
        default=8,
        help="DE generations per start (8)",
    )
    p.add_argument(
        "--seed",
        type=seed_int("--seed"),
        default=20210,
        help="master seed of the CRN simulation seeds",
    )
    p.add_argument(
        "--stats",
        choices=("counts", "counts+drift", "counts+ratings"),
        default="counts",
        help="fitted statistics: crash and strategy-change counts (default), or also the "
        "peak drift excursion per level (see docs/recovery/fit-statistics.md), or also the "
        "1-7 probe ratings through the participant's own mapping (analysis/fit/ratings.py)",
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="posterior from simulated moments smoothed over neighbouring grid cells "
        "(default; --no-smooth: each cell's own simulations; see analysis.fit)",
    )


def fit_settings(args: argparse.Namespace):
    from soclab.analysis.fit.optimise import FitSettings

    return FitSettings(
        sim_reps=args.sim_reps,
        seed=args.seed,
        starts=args.starts,
        popsize=args.popsize,
        maxiter=args.maxiter,
        stats=args.stats,
        smooth=args.smooth,
    )


def fit_handler(args: argparse.Namespace) -> int:
    from soclab.analysis.fit.io import fit_participant
    from soclab.analysis.scaleout import show_progress
    from soclab.cli.database import open_db
    from soclab.common import progress

    database = open_db(args)  # read, and the fit stored beside the participant's data
    with show_progress("fit: simulations" if progress.wanted(args.json) else None):
        doc = fit_participant(
            args.participant,
            database,
            fit_settings(args),
            scheduler=scheduler_address(args),
            workers=args.workers,
            record=not args.no_record,
            include_pilot=args.include_pilot,
        )
    if args.json:
        print_json(doc)
        return 0
    u = doc["uncertainty"]
    print(
        f"fit of {doc['participant']} ({doc['method']}, {doc['backend']}, {doc['seconds']:.1f} s)"
    )
    print(
        f"  levels: {', '.join(doc['level_ids'])}; {doc['n_counts']} counts from {len(doc['run_ids'])} runs"
    )
    for name in ("k", "threshold"):
        e = u[name]
        print(
            f"  {name:<9} posterior mean {e['posterior_mean']:.3f} (SD {e['sd']:.3f}, "
            f"95% {e['ci95'][0]:.2f}..{e['ci95'][1]:.2f}); best lattice point {doc[name]:.3f}"
        )
    print(f"  full model: logL {doc['loglik']:.2f}, AIC {doc['aic']:.2f}, BIC {doc['bic']:.2f}")
    print(
        f"  baseline:   logL {doc['baseline_loglik']:.2f}, AIC {doc['baseline_aic']:.2f}, BIC {doc['baseline_bic']:.2f}"
    )
    print(
        f"  preferred by AIC: {doc['preferred_by_aic']}; {doc['n_simulated_runs']} simulated runs"
    )
    if doc.get("ratings"):
        _print_ratings(doc)
    for note in doc["skipped"]:
        print(f"  skipped {note}")
    if doc.get("fit_ids"):
        print(
            f"  stored as fit {doc['fit_ids']['full']} (full) and {doc['fit_ids']['baseline']} (baseline)"
        )
    return 0


def _print_ratings(doc: dict[str, Any]) -> None:
    r = doc["ratings"]
    m = r["mapping"]
    cats = m["categories"]
    print(
        f"  ratings: {doc['n_ratings']} ({cats[0]}-{cats[-1]} used), judgement peak-end "
        f"w_peak {m['w_peak']:.2f}; mapping slope {m['slope']:.2f}, cut points "
        + " ".join(f"{c:.2f}" for c in m["cuts"])
        + f"; ratings logL {r['loglik_ratings']:.2f} (baseline {r['baseline_loglik_ratings']:.2f})"
    )
    w = r["without_ratings"]
    print(
        f"  without the ratings (counts only): K {w['k']:.3f}, threshold {w['threshold']:.3f}, "
        f"AIC {w['aic']:.2f}, BIC {w['bic']:.2f} (baseline AIC {w['baseline_aic']:.2f}); "
        f"with them: AIC {doc['aic']:.2f}, BIC {doc['bic']:.2f} ({r['n_params_full']} parameters)"
    )
