"""``soclab paper``: the paper's simulation grid, figures and report (SPEC §8).

    soclab paper [--seeds N] [--out DIR] [--workers N] [--seed MASTER] [--db URL] [--json]

Runs the baseline and the nine K × CCL-threshold setups on the six paper levels,
N seeds each, records every run's summary (and the example runs in full) in the
database, and writes ``results.png/svg``, ``dynamics.png/svg``, ``report.md``,
``cells.csv`` and ``runs.csv`` into DIR (default ``paper-out``).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from soclab.analysis.paper import DEFAULT_MASTER_SEED, DEFAULT_SEEDS

#: Most seeds per cell: the paper used 20; 10 cells x 6 levels x 10 000 is 600 000 runs.
MAX_SEEDS = 10_000


def add_parser(subparsers: Any) -> None:
    """Register ``paper`` on the soclab command line."""
    from soclab.common.cliutil import add_db_argument, output_dir, positive_int, seed_int

    p = subparsers.add_parser(
        "paper",
        help="run the paper's simulation grid; write figures, report.md and cells.csv",
        description=(
            "The simulation study of Kahl et al. (2021) §4: baseline and K x CCL-threshold "
            "setups on the six paper levels, N seeds per cell, with figures and a report "
            "that tests each of the paper's claims."
        ),
    )
    p.add_argument(
        "--seeds",
        type=positive_int("--seeds", MAX_SEEDS),
        default=DEFAULT_SEEDS,
        help=f"seeds per cell, 1..{MAX_SEEDS} (default 20)",
    )
    p.add_argument(
        "--out",
        type=output_dir("--out"),
        default="paper-out",
        help="output directory (default paper-out)",
    )
    p.add_argument(
        "--workers",
        type=positive_int("--workers", 512),
        default=None,
        help="worker processes (default: the machine's cores)",
    )
    p.add_argument(
        "--seed",
        type=seed_int("--seed"),
        default=DEFAULT_MASTER_SEED,
        help=f"master seed of the run seeds (default {DEFAULT_MASTER_SEED})",
    )
    p.add_argument(
        "--no-noise",
        action="store_true",
        help="run the model without its sensorimotor noise (a sensitivity check; model/NOTES.md)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    add_db_argument(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run the study and print where everything went, with the claims' verdicts."""
    from soclab.analysis.paper import run_paper

    def log(msg: str) -> None:
        if not args.json:
            print(msg, file=sys.stderr)

    doc = run_paper(
        args.seeds,
        args.out,
        workers=args.workers,
        db=getattr(args, "db", None),
        master_seed=args.seed,
        progress=not args.no_progress,
        log=log,
        noise=not args.no_noise,
    )
    if args.json:
        from soclab.common.cliutil import print_json

        print_json(doc)
        return 0
    print(
        f"paper grid: {doc['n_runs']} runs ({doc['n_seeds']} seeds per cell) in "
        f"{doc['timings']['total_s']:.1f} s on {doc['workers']} worker(s)"
    )
    for c in doc["claims"]:
        print(f"  claim {c['id']}: {c['verdict']}")
    print(f"report: {doc['files']['report']}")
    print(f"figures: {doc['files']['results']}, {doc['files']['dynamics']}")
    if doc["database"]:
        print(f"recorded in {doc['database']['db']}")
    return 0
