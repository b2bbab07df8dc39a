"""``soclab fit`` (docs/design.md §7, §8), and the options it shares with ``soclab recover``
(:mod:`soclab.cli.recover`).

    soclab fit PARTICIPANT [PARTICIPANT ...] | --all [--out FILE.csv] [--bank-dir DIR | --no-bank-cache] [--precompute]
               [--sim-reps R] [--starts N] [--seed S] [--stats counts|counts+drift|counts+ratings] [--no-smooth]
               [--workers N | --dask [--workers N] | --scheduler ADDRESS] [--no-record] [--include-pilot] [--json] [--db URL]
    soclab recover [--n N] [--reps R[,R...]] [--levels L[,L...]] [--replications N]
               [--n-baseline M] [--study FILE] [--sim-reps R] [--out DIR] [--stats counts|counts+drift|counts+ratings] [--no-smooth]
               [--bank-dir DIR | --no-bank-cache] [--workers N | --dask | --scheduler ADDRESS] [--json]

``fit`` estimates fixed K and the CCL threshold for one participant from per-level
crash and strategy-change counts (``--stats counts+drift``: and the peak drift
excursion after each drift onset, which carries K; synthetic likelihood, common random numbers,
differential evolution on a 0.025 lattice from several starts; see
:mod:`analysis.fit`), scores the baseline as the competitor and stores both in the
``fit`` table. ``recover`` runs the same pipeline on synthetic participants with
known parameters (see :mod:`analysis.recover`).

The simulation bank of a fit depends only on the protocol and the model version, so it
is kept on disk (:mod:`analysis.fit.bank_store`; ``fit-bank/`` beside the SQLite file,
``--bank-dir`` elsewhere, ``--no-bank-cache`` not at all): a second fit on the same
levels reads it instead of simulating. Several codes or ``--all`` (every human
participant) fit one after the other with that bank and write one table
(:mod:`analysis.fit.batch`) to stdout, ``--out FILE.csv`` and ``--json``.

``--dask`` starts a ``distributed.LocalCluster``; ``--scheduler ADDRESS`` uses a
running cluster; otherwise ``--workers N`` local processes (default 2 for fit,
serial with 1). Same seeds give the same numbers on every backend.
"""

from __future__ import annotations

import argparse
from typing import Any

from soclab.common.cliutil import (
    add_db_argument,
    output_file,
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
        help="fit K and the CCL threshold to participants (baseline as competitor)",
        description="Simulation-based fit of the SoC model to a participant's crash and "
        "strategy-change counts per level.",
    )
    p.add_argument("participant", metavar="PARTICIPANT", nargs="*", help="participant code(s)")
    p.add_argument("--all", action="store_true", help="fit every human participant of the database")
    p.add_argument(
        "--out",
        type=output_file("--out"),
        default=None,
        metavar="FILE.csv",
        help="also write the table of fits (one row per participant) as CSV",
    )
    bank_args(p)
    p.add_argument(
        "--precompute",
        action="store_true",
        help="first simulate the whole 41x41 lattice of the levels into the bank (large "
        "batches, run at full speed); every later fit on those levels is then a lookup. "
        "Worth it from about ten participants on one protocol",
    )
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


def bank_args(p: argparse.ArgumentParser) -> None:
    """``--bank-dir DIR | --no-bank-cache``: where the simulation bank is kept."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--bank-dir",
        default=None,
        metavar="DIR",
        help="where the simulation bank is kept (default: $SOCLAB_BANK_DIR, else fit-bank/ "
        "beside the SQLite file of the participants' database)",
    )
    g.add_argument(
        "--no-bank-cache",
        action="store_true",
        help="simulate the bank afresh and keep it only for this command",
    )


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


def bank_store(args: argparse.Namespace, database: Any = None) -> Any:
    """The bank store ``fit`` uses (see the options ``--bank-dir`` and ``--no-bank-cache``),
    by default beside ``database`` (the one the command opened)."""
    from soclab.analysis.fit.bank_store import BankStore, default_dir

    if args.no_bank_cache:
        return BankStore(None)
    return BankStore(args.bank_dir or default_dir(database))


def fit_handler(args: argparse.Namespace) -> int:
    from soclab.analysis.fit.io import fit_participant
    from soclab.analysis.scaleout import show_progress
    from soclab.cli.database import open_db
    from soclab.common import progress
    from soclab.common.errors import BadInput

    if args.all and args.participant:
        raise BadInput("fit: give participant codes or --all, not both")
    if not args.all and not args.participant:
        raise BadInput("fit: give a participant code (or several), or --all")
    database = open_db(args)  # read, and the fits stored beside the participants' data
    if args.all or len(args.participant) > 1 or args.out:
        return _fit_many(args, database)
    with show_progress("fit: simulations" if progress.wanted(args.json) else None):
        doc = fit_participant(
            args.participant[0],
            database,
            fit_settings(args),
            scheduler=scheduler_address(args),
            workers=args.workers,
            record=not args.no_record,
            include_pilot=args.include_pilot,
            store=bank_store(args, database),
            precompute=args.precompute,
        )
    if args.json:
        print_json(doc)
        return 0
    _print_fit(doc)
    return 0


def _fit_many(args: argparse.Namespace, db: Any) -> int:
    from soclab.analysis.fit.batch import fit_many, human_codes
    from soclab.common import progress
    from soclab.common.errors import BadInput

    codes = human_codes(db) if args.all else list(dict.fromkeys(args.participant))
    if not codes:
        raise BadInput("fit --all: the database has no human participant with a session")
    out = fit_many(
        codes,
        db,
        fit_settings(args),
        scheduler=scheduler_address(args),
        workers=args.workers,
        record=not args.no_record,
        store=bank_store(args, db),
        progress=progress.wanted(args.json),
        precompute=args.precompute,
        include_pilot=args.include_pilot,
    )
    if args.out:
        _write_csv(args.out, out["columns"], out["table"])
    if args.json:
        print_json(out)
        return 0
    _print_table(out)
    if args.out:
        print(f"table written to {args.out}")
    return 0


def _write_csv(path: str, columns: list[str], rows: list[dict[str, Any]]) -> None:
    """The table as CSV, written whole to a temporary file and renamed into place."""
    import csv
    import os
    import tempfile
    from pathlib import Path

    target = Path(path)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _print_table(out: dict[str, Any]) -> None:
    print(
        f"fit of {out['fitted']} of {out['participants']} participants "
        f"({out['seconds']:.1f} s, {out['simulated_runs']} simulated runs; bank "
        f"{out['bank_dir'] or 'in memory'})"
    )
    w = max([4, *(len(r["code"]) for r in out["table"])])
    head = (
        f"{'code':<{w}} {'runs':>4}  {'K':>5} {'K mean':>6} {'95%':>9}  {'T':>5} {'T mean':>6} "
        f"{'95%':>9}  {'AIC':>8} {'base AIC':>8} {'BIC':>8} {'base BIC':>8} {'pref':<8} flags"
    )
    print(head)
    for r in out["table"]:
        if r["k"] is None:
            print(f"{r['code']:<{w}} {'':>4}  {r['flags']}")
            continue
        print(
            f"{r['code']:<{w}} {r['runs']:>4}  {r['k']:>5.3f} {r['k_mean']:>6.3f} "
            f"{r['k_lo95']:>4.2f}-{r['k_hi95']:<4.2f}  {r['threshold']:>5.3f} "
            f"{r['threshold_mean']:>6.3f} {r['threshold_lo95']:>4.2f}-{r['threshold_hi95']:<4.2f}  "
            f"{r['aic']:>8.2f} {r['baseline_aic']:>8.2f} {r['bic']:>8.2f} {r['baseline_bic']:>8.2f} "
            f"{r['preferred']:<8} {r['flags']}"
        )


def _print_fit(doc: dict[str, Any]) -> None:
    u = doc["uncertainty"]
    print(
        f"fit of {doc['participant']} ({doc['method']}, {doc['backend']}, {doc['seconds']:.1f} s)"
    )
    names = doc["level_names"]
    if len(names) <= 6:
        print(
            f"  levels: {', '.join(names)}; {doc['n_counts']} counts from {len(doc['run_ids'])} runs"
        )
    else:
        print(f"  {len(names)} levels, {doc['n_counts']} counts from {len(doc['run_ids'])} runs:")
        for name, n in zip(names, doc["level_runs"], strict=True):
            print(f"    {name}: {n} run{'s' if n != 1 else ''}")
    for name in ("k", "threshold"):
        e = u[name]
        print(
            f"  {name:<9} posterior mean {e['posterior_mean']:.3f} (SD {e['sd']:.3f}, "
            f"95% {e['ci95'][0]:.2f}..{e['ci95'][1]:.2f}); best lattice point {doc[name]:.3f}"
        )
    if doc["identifiability"]["message"]:
        print(f"  {doc['identifiability']['message']}")
    print(f"  full model: logL {doc['loglik']:.2f}, AIC {doc['aic']:.2f}, BIC {doc['bic']:.2f}")
    print(
        f"  baseline:   logL {doc['baseline_loglik']:.2f}, AIC {doc['baseline_aic']:.2f}, BIC {doc['baseline_bic']:.2f}"
    )
    b = doc["bank"]
    print(
        f"  preferred by AIC: {doc['preferred_by_aic']}; {doc['n_simulated_runs']} simulated runs"
        f" ({b['runs_per_candidate']} per candidate; {b['points_read']} level points read from"
        f" the bank{' in ' + b['dir'] if b['dir'] else ''})"
    )
    if doc.get("ratings"):
        _print_ratings(doc)
    for note in doc["skipped"]:
        print(f"  skipped {note}")
    if doc.get("fit_ids"):
        print(
            f"  stored as fit {doc['fit_ids']['full']} (full) and {doc['fit_ids']['baseline']} (baseline)"
        )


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
