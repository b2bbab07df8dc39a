"""``soclab fit`` and ``soclab recover`` (docs/design.md §7, §8).

    soclab fit PARTICIPANT [--sim-reps R] [--starts N] [--seed S] [--stats counts|counts+drift|counts+ratings] [--no-smooth]
               [--workers N | --dask [--workers N] | --scheduler ADDRESS] [--no-record] [--json] [--db URL]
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
    output_dir,
    positive_int,
    print_json,
    seed_int,
    whole_number,
)

#: Upper bounds of the counts: far beyond any useful setting (the defaults are
#: single digits), low enough that a typo cannot start a computation of years.
MAX_REPS = 1000  # runs per level and candidate, runs per level of a synthetic participant
MAX_PARTICIPANTS = 10_000  # synthetic participants of recover
MAX_OPTIMISER = 1000  # starts, population multiplier, generations
MAX_WORKERS = 512


def _reps_list(text: str) -> list[int]:
    one = positive_int("--reps", MAX_REPS)
    out = []
    for part in text.split(","):
        try:
            out.append(one(part))
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{exc} (in {text!r})"[:200]) from None
    return out


def _levels_list(text: str) -> list[str]:
    """Bundled level ids from a comma list of ids or aliases (fits use bundled levels only)."""
    from soclab.levels.registry import PRACTICE_LEVEL, resolve_id

    out = []
    for part in text.split(","):
        level_id = resolve_id(part.strip())
        if level_id is None:
            raise argparse.ArgumentTypeError(
                f"--levels: {part!r} in {text!r} is not a bundled level id or alias "
                "(see soclab levels list)"
            )
        if level_id == PRACTICE_LEVEL:
            raise argparse.ArgumentTypeError(
                f"--levels: {part!r} in {text!r} is the practice level, which fits leave out"
            )
        if level_id in out:
            raise argparse.ArgumentTypeError(f"--levels: {part!r} appears twice in {text!r}")
        out.append(level_id)
    return out


def _backend_args(p: argparse.ArgumentParser, default_workers: int | None) -> None:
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


def _scheduler(args: argparse.Namespace) -> str | None:
    if args.scheduler:
        return args.scheduler
    return "local" if args.dask else None


def add_parser(subparsers: Any) -> None:
    """Register ``fit`` and ``recover``."""
    p = subparsers.add_parser(
        "fit",
        help="fit K and the CCL threshold to one participant (baseline as competitor)",
        description="Simulation-based fit of the SoC model to one participant's crash and "
        "strategy-change counts per level.",
    )
    p.add_argument("participant", metavar="PARTICIPANT", help="participant code")
    _fit_args(p)
    p.add_argument("--no-record", action="store_true", help="do not store the fit in the database")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    _backend_args(p, 2)
    add_db_argument(p)
    p.set_defaults(func=fit_handler)

    r = subparsers.add_parser(
        "recover",
        help="parameter and model recovery on a protocol (default: the paper levels)",
        description="Fit synthetic participants with known parameters through the fit pipeline.",
    )
    r.add_argument(
        "--n",
        type=positive_int("--n", MAX_PARTICIPANTS),
        default=50,
        help="synthetic full-model participants (50)",
    )
    r.add_argument(
        "--reps", type=_reps_list, default=[1, 3], help="runs per level, e.g. 1,3,10 (1,3)"
    )
    r.add_argument(
        "--levels",
        type=_levels_list,
        default=None,
        help="the protocol's levels, bundled ids or aliases, e.g. a,d,f "
        "(default: the six paper levels)",
    )
    r.add_argument(
        "--study",
        metavar="FILE",
        default=None,
        help="the protocol's levels are this study's trial levels (bundled: factorial, paper); "
        "--reps runs of each",
    )
    r.add_argument(
        "--precompute",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="simulate the whole 41x41 lattice first (default; --no-precompute: only the "
        "points the fits ask for, cheaper with many levels and few participants)",
    )
    r.add_argument(
        "--replications",
        type=positive_int("--replications", 100),
        default=1,
        help="repeat with new participants and new CRN seeds; the recommendation takes "
        "the lowest r (1)",
    )
    r.add_argument(
        "--n-baseline",
        type=whole_number("--n-baseline", 0, MAX_PARTICIPANTS),
        default=None,
        help="baseline participants (n/5)",
    )
    r.add_argument(
        "--design-seed",
        type=seed_int("--design-seed"),
        default=7,
        help="seed of the parameter design",
    )
    r.add_argument(
        "--out",
        metavar="DIR",
        type=output_dir("--out"),
        default=None,
        help="write scatter plots and recovery.json (checked before the work starts)",
    )
    _fit_args(r)
    r.add_argument("--json", action="store_true", help="print one JSON document")
    _backend_args(r, 2)
    add_db_argument(r)
    r.set_defaults(func=recover_handler)


def _fit_args(p: argparse.ArgumentParser) -> None:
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
        "1-7 probe ratings through the participant's own mapping (analysis/fit_ratings.py)",
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="posterior from simulated moments smoothed over neighbouring grid cells "
        "(default; --no-smooth: each cell's own simulations; see analysis.fit)",
    )


def _settings(args: argparse.Namespace):
    from soclab.analysis.fit import FitSettings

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
    from soclab.analysis.fit import fit_participant
    from soclab.analysis.scaleout import show_progress
    from soclab.common import progress

    with show_progress("fit: simulations" if progress.wanted(args.json) else None):
        doc = fit_participant(
            args.participant,
            getattr(args, "db", None),
            _settings(args),
            scheduler=_scheduler(args),
            workers=args.workers,
            record=not args.no_record,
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


def recover_handler(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from soclab.analysis.recover import run_recovery
    from soclab.common import progress

    doc = run_recovery(
        args.n,
        args.reps,
        n_baseline=args.n_baseline,
        settings=_settings(args),
        level_ids=args.levels,
        seed=args.design_seed,
        replications=args.replications,
        scheduler=_scheduler(args),
        workers=args.workers,
        out_dir=args.out,
        progress=progress.wanted(args.json),
        study=args.study,
        precompute=args.precompute,
    )
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "recovery.json").write_text(json.dumps(doc, indent=2, default=float))
    if args.json:
        print_json(doc)
        return 0
    print(
        f"recovery: n = {doc['n']} full + {doc['n_baseline']} baseline synthetic participants, "
        f"{len(doc['levels'])} levels, {doc['seconds']:.0f} s, {doc['n_simulated_runs']} simulated runs, "
        f"stats {doc['settings']['stats']}"
    )

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.2f}"

    for e in doc["by_reps"]:
        print(f"  {e['reps']:>3} runs/level:")
        for label, key in (
            ("posterior mean", "recovery_posterior_mean"),
            ("best point", "recovery"),
        ):
            rec = e[key]
            parts = [
                f"{name} r {fmt(rec[name]['r'])} bias {rec[name]['bias']:+.3f} "
                f"RMSE {rec[name]['rmse']:.3f}"
                for name in ("k", "threshold")
            ]
            print(
                f"      {label:<15} {'; '.join(parts)}; r(K^, T^) {fmt(rec['r_recovered_k_threshold'])}"
            )
        bins = e["recovery_posterior_mean"]["k"]["by_range"]
        print(
            "      RMSE of K (posterior mean) by true K: "
            + ", ".join(
                f"{b['true_from']:.1f}-{b['true_to']:.1f} {fmt(b['rmse'])}" for b in bins if b["n"]
            )
        )
        if "ratings_recovery" in e:
            print(
                "      judgement/mapping: "
                + "; ".join(
                    f"{name} r {fmt(v['r'])} bias {v['bias']:+.3f} RMSE {v['rmse']:.3f}"
                    for name, v in e["ratings_recovery"].items()
                    if v["n"]
                )
            )
        c = e["model_confusion"]
        print(
            f"      model recovery (AIC): "
            f"full->full {c['full']['full']}, full->baseline {c['full']['baseline']}, "
            f"baseline->baseline {c['baseline']['baseline']}, baseline->full {c['baseline']['full']}"
        )
    if doc["replications"] > 1:
        print(f"  across {doc['replications']} replications (r: mean (lowest to highest)):")
        for e in doc["across_replications"]:
            parts = []
            for label, key in (
                ("posterior mean", "recovery_posterior_mean"),
                ("best point", "recovery"),
            ):
                rs = "; ".join(
                    f"{name} {fmt(e[key][name]['mean'])} ({fmt(e[key][name]['lowest'])} to "
                    f"{fmt(e[key][name]['highest'])})"
                    for name in ("k", "threshold")
                )
                parts.append(f"{label}: {rs}")
            print(f"  {e['reps']:>5} runs/level  " + " | ".join(parts))
    rec = doc["recommendation"]
    print(f"  recommendation ({rec['basis']}, --stats {rec['stats']}): {rec['note']}")
    return 0
