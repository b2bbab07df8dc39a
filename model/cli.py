"""``soclab simulate``: run the model on a level and report per-run outcomes (SPEC §8).

    soclab simulate --level ID [--baseline | --k K --threshold T] [--seeds N] [--json] [--db URL]

Prints per run: crashes, strategy selections and mean LL / HL SoC (one JSON
document with ``--json``). When a database is named (``--db URL`` before or after
the command, or ``$SOCLAB_DB``), every run is recorded through
:class:`data.recorder.Recorder`: a model session per parameter set, frames, model
internals, events and probe answers.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np
from soclab.common.errors import BadInput


def run_seeds(master: int, n: int) -> list[int]:
    """Per-run seeds derived from a master seed: SeedSequence([master, run]) as 63-bit ints."""
    out = []
    for i in range(n):
        state = np.random.SeedSequence([master, i]).generate_state(1, np.uint64)[0]
        out.append(int(state >> np.uint64(1)))
    return out


def _unit_float(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be a number in [0, 1], got {text!r}"
            ) from None
        if not 0.0 <= v <= 1.0:
            raise argparse.ArgumentTypeError(f"{name} must lie in [0, 1], got {text}")
        return v

    return parse


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def add_parser(subparsers: Any) -> None:
    """Register ``simulate`` on the soclab command line."""
    p = subparsers.add_parser(
        "simulate",
        help="run the SoC model on a level",
        description="Run the SoC model (Kahl et al. 2021) on one level, one run per seed.",
    )
    p.add_argument("--level", required=True, help="level id, alias (a..f) or TOML path")
    p.add_argument("--baseline", action="store_true", help="SCL only with dynamic K (no CCL)")
    p.add_argument(
        "--k",
        type=_unit_float("--k"),
        default=None,
        help="fixed Kalman gain K in [0, 1] (default 0.5)",
    )
    p.add_argument(
        "--threshold",
        type=_unit_float("--threshold"),
        default=None,
        help="CCL threshold in [0, 1] (default 0.5)",
    )
    p.add_argument("--seeds", type=_positive_int, default=20, help="number of runs (default 20)")
    p.add_argument(
        "--master-seed", type=int, default=0, help="master seed the run seeds derive from"
    )
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument(
        "--db", metavar="URL", default=argparse.SUPPRESS, help="record the runs in this database"
    )
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run the simulation, print the outcome, record it when a database is named."""
    from soclab.levels.registry import load_level
    from soclab.model.agent import simulate
    from soclab.model.params import ModelParams

    if args.baseline and (args.k is not None or args.threshold is not None):
        raise BadInput(
            "simulate: --baseline has no K or threshold; give either --baseline or --k/--threshold"
        )
    if args.baseline:
        params = ModelParams.baseline()
    else:
        params = ModelParams.full(
            k=0.5 if args.k is None else args.k,
            threshold=0.5 if args.threshold is None else args.threshold,
        )
    level = load_level(args.level)
    db = getattr(args, "db", None) or os.environ.get("SOCLAB_DB")
    seeds = run_seeds(args.master_seed, args.seeds)
    result = simulate(
        level, params, seeds, record_internals=db is not None, record_frames=db is not None
    )
    runs = result.summary()
    run_ids: list[int] = []
    if db is not None:
        run_ids = record(db, level, result, args.master_seed)
    doc = {
        "level": level.id,
        "level_hash": level.content_hash,
        "params": params.to_dict(),
        "master_seed": args.master_seed,
        "runs": runs,
        "mean": {
            "crashes": float(np.mean(result.crashes)),
            "strategy_selections": float(np.mean(result.strategy_selections)),
            "ll_soc": float(np.mean(result.mean_ll_soc)),
            "hl_soc": None if params.variant == "baseline" else float(np.mean(result.mean_hl_soc)),
        },
        "recorded_run_ids": run_ids,
    }
    if args.json:
        from soclab.common.cliutil import print_json

        print_json(doc)
        return 0
    label = (
        "baseline (SCL only, dynamic K)"
        if args.baseline
        else f"full model K={params.k} threshold={params.threshold}"
    )
    print(f"{level.id}: {label}, {len(seeds)} runs")
    print(
        f"{'run':>4} {'seed':>20} {'crashes':>7} {'selections':>10} {'LL SoC':>7} {'HL SoC':>7}  strategies"
    )
    for i, r in enumerate(runs):
        hl = "-" if r["mean_hl_soc"] is None else f"{r['mean_hl_soc']:.3f}"
        strat = " ".join(r["strategies"]) or "-"
        print(
            f"{i:>4} {r['seed']:>20} {r['crashes']:>7} {r['strategy_selections']:>10} "
            f"{r['mean_ll_soc']:>7.3f} {hl:>7}  {strat}"
        )
    m = doc["mean"]
    hl = "-" if m["hl_soc"] is None else f"{m['hl_soc']:.3f}"
    print(
        f"mean: crashes {m['crashes']:.2f}, selections {m['strategy_selections']:.2f}, "
        f"LL SoC {m['ll_soc']:.3f}, HL SoC {hl}"
    )
    if run_ids:
        print(f"recorded runs {run_ids[0]}..{run_ids[-1]}")
    return 0


def record(db: str, level, result, master_seed: int) -> list[int]:
    """Record a simulation's runs in the database at ``db`` (see analysis.simstore)."""
    from soclab.analysis.simstore import record_simulation
    from soclab.data.recorder import Recorder

    with Recorder(db) as rec:
        return record_simulation(
            rec, level, result, master_seed=master_seed, config={"command": "simulate"}
        )
