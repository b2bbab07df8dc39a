"""``soclab recover`` (docs/design.md §7, §8): parameter and model recovery on a protocol.

    soclab recover [--n N] [--reps R[,R...]] [--levels L[,L...]] [--replications N]
               [--n-baseline M] [--study FILE] [--sim-reps R] [--out DIR] [--stats counts|counts+drift|counts+ratings] [--no-smooth]
               [--bank-dir DIR | --no-bank-cache] [--workers N | --dask | --scheduler ADDRESS] [--json]

Runs the pipeline of ``soclab fit`` (:mod:`soclab.cli.fit`, whose options it shares) on
synthetic participants with known parameters (see :mod:`analysis.recover.run`). The
fit's common-random-number simulations are read from and written to the bank store
``soclab fit`` uses (:mod:`analysis.fit.bank_store`), so a second recovery on the same
protocol, and a fit after it, simulate only what the store lacks; the synthetic
participants' own runs are simulated anew each time, from seeds the bank never uses.
"""

from __future__ import annotations

import argparse
from typing import Any

from soclab.cli.fit import (
    MAX_REPS,
    backend_args,
    bank_args,
    bank_store,
    fit_args,
    fit_settings,
    scheduler_address,
)
from soclab.common.cliutil import (
    output_dir,
    positive_int,
    print_json,
    seed_int,
    whole_number,
)

MAX_PARTICIPANTS = 10_000  # synthetic participants of recover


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


def add_parser(subparsers: Any) -> None:
    """Register ``recover``."""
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
    fit_args(r)
    bank_args(r)
    r.add_argument("--json", action="store_true", help="print one JSON document")
    backend_args(r, 2)
    r.set_defaults(func=recover_handler)


def recover_handler(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from soclab.analysis.recover.run import run_recovery
    from soclab.common import progress

    doc = run_recovery(
        args.n,
        args.reps,
        n_baseline=args.n_baseline,
        settings=fit_settings(args),
        level_ids=args.levels,
        seed=args.design_seed,
        replications=args.replications,
        scheduler=scheduler_address(args),
        workers=args.workers,
        out_dir=args.out,
        progress=progress.wanted(args.json),
        study=args.study,
        precompute=args.precompute,
        store=bank_store(args),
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
