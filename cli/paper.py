"""``soclab paper``: the paper's simulation grid, figures and report (docs/design.md §8).

    soclab paper [--seeds N] [--out DIR] [--workers N] [--seed MASTER]
                 [--noise both|off|on | --no-noise] [--ccl compas|paper|both]
                 [--db URL | --into-participants-db] [--json]

Runs the baseline and the nine K × CCL-threshold setups on the six paper levels,
N seeds each, noise-free and with the model's default noise (``--noise both``, the
default: a researcher sees at once which verdicts depend on the noise; ``--noise off``
or ``--no-noise`` runs only the noise-free model, ``--noise on`` only the noisy one),
with the model's default CCL (``--ccl compas``: the selection boost, depletion penalty
and explanation of low SoC of the authors' code on), without those mechanisms
(``--ccl paper``: ``ModelParams.without_compas_ccl()``) or both side by side.
Records every run's summary (and the example runs in full) in the simulations'
database (``data/soclab-sim.sqlite`` beside the participants' one, or the project
file's ``simulations``; see :mod:`data.database`), and
writes into DIR (default ``paper-out``): ``report.md`` (each claim ruled on per noise
setting, side by side, strategy changes at 10 ms steps; the claims that use them also
at 50 ms steps and around the model's monitor-triggered selections), ``cells.csv``,
``k_effect.csv``, ``runs.csv`` (all with ``noise`` and ``ccl`` columns), and per setting
``results.png/svg`` and ``dynamics.png/svg`` (``-noise-free`` appended to the
noise-free figures' names, ``-paper-ccl`` to those without COMPAS's mechanisms).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from soclab.analysis.paper.constants import (
    CCL_CHOICES,
    DEFAULT_SEEDS,
    NOISE_CHOICES,
    setting_label,
)
from soclab.common.seeding import DEFAULT_MASTER_SEED

#: Most seeds per cell: the paper used 20; 10 cells x 6 levels x 10 000 is 600 000 runs.
MAX_SEEDS = 10_000


def add_parser(subparsers: Any) -> None:
    """Register ``paper`` on the soclab command line."""
    from soclab.cli.database import add_into_participants_option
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
    noise = p.add_mutually_exclusive_group()
    noise.add_argument(
        "--noise",
        choices=list(NOISE_CHOICES),
        default="both",
        help=(
            "which noise settings to run: both (default; every claim is ruled on noise-free "
            "and with the default noise, side by side), off (noise-free only) or on (default "
            "noise only); model/NOTES.md"
        ),
    )
    noise.add_argument(
        "--no-noise",
        dest="noise",
        action="store_const",
        const="off",
        help="the same as --noise off: only the noise-free model (ModelParams.without_noise())",
    )
    p.add_argument(
        "--ccl",
        choices=list(CCL_CHOICES),
        default="compas",
        help=(
            "which CCL to run: compas (default; the model's defaults, with the selection boost, "
            "depletion penalty and explanation of low SoC of the authors' code), paper "
            "(ModelParams.without_compas_ccl(): only what the paper describes) or both, side "
            "by side"
        ),
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    add_db_argument(p)
    add_into_participants_option(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run the study and print where everything went, with the claims' verdicts."""
    from soclab.analysis.paper.run import run_paper
    from soclab.cli.database import open_db, simulation_purpose

    # The simulations' database unless --db or --into-participants-db says otherwise;
    # opened (and named on stderr) before the grid, so a bad one costs no simulation.
    database = open_db(args, purpose=simulation_purpose(args), write=True)

    def log(msg: str) -> None:
        if not args.json:
            print(msg, file=sys.stderr)

    doc = run_paper(
        args.seeds,
        args.out,
        workers=args.workers,
        db=database,
        master_seed=args.seed,
        progress=not args.no_progress,
        log=log,
        noise=args.noise,
        ccl=args.ccl,
    )
    if args.json:
        from soclab.common.cliutil import print_json

        print_json(doc)
        return 0
    print(
        f"paper grid: {doc['n_runs']} runs ({doc['n_seeds']} seeds per cell) in "
        f"{doc['timings']['total_s']:.1f} s on {doc['workers']} worker(s)"
    )
    settings = doc["settings"]
    with_ccl = len(doc["ccl"]) > 1
    print("  claim: " + " | ".join(setting_label(s, with_ccl) for s in settings))
    for i, c in enumerate(doc["claims"][settings[0]]):
        verdicts = " | ".join(doc["claims"][s][i]["verdict"] for s in settings)
        print(f"  {c['key']}: {verdicts}")
    files = doc["files"]
    print(f"report: {files['report']}")
    print(f"tables: {files['cells']}, {files['k_effect']}, {files['runs']}")
    figures = [v for k, v in files.items() if k.startswith(("results", "dynamics"))]
    print(f"figures: {', '.join(figures)}")
    if doc["database"]:
        print(f"recorded in {doc['database']['db']}")
    return 0
