"""``soclab play``: a participant session in the pygame app."""

from __future__ import annotations

import argparse
import os
import sys

from soclab.common.cliutil import (
    add_db_argument,
    add_model_options,
    output_dir,
    real_number,
    seed_int,
)

#: Shortest interval of ``--probe-every``: each probe waits for an answer, so a
#: shorter one would leave no play between probes.
MIN_PROBE_EVERY_S = 1.0
#: Longest ``--probe-every`` and ``--break-seconds``: an hour; beyond that a value is a typo.
MAX_SECONDS = 3600.0


def participant_code(text: str) -> str:
    """argparse type: a pseudonymous participant code (see experiment.plan.validate_code)."""
    from soclab.common.errors import BadInput
    from soclab.common.seeding import validate_code

    try:
        return validate_code(text)
    except BadInput as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="run a participant session (keyboard, bot or model)")
    p.add_argument(
        "--participant",
        required=True,
        metavar="CODE",
        type=participant_code,
        help="pseudonymous code, e.g. P001 (its number picks the level order; the whole "
        "code seeds the disturbances)",
    )
    p.add_argument(
        "--pilot",
        action="store_true",
        help="windowed, with a visible PILOT marker; the session is flagged pilot",
    )
    p.add_argument(
        "--levels",
        default=None,
        help="comma-separated level ids, aliases or files (default: the six paper levels)",
    )
    p.add_argument(
        "--study",
        metavar="FILE",
        default=None,
        help="run a study file (or a bundled one: paper, factorial, fitting): its trials in its "
        "order with its seeds, conditions and probes, instead of the paper levels",
    )
    p.add_argument(
        "--agent",
        default="keyboard",
        choices=["keyboard", "bot", "model"],
        help="who steers: a person, the scripted bot, or the model",
    )
    p.add_argument(
        "--no-practice", dest="practice", action="store_false", help="skip the practice level"
    )
    p.add_argument(
        "--scale",
        default=None,
        choices=["1-7", "0-100"],
        help="probe scale (default 1-7; a study's own with --study)",
    )
    p.add_argument(
        "--probe-every",
        type=real_number("--probe-every", MIN_PROBE_EVERY_S, MAX_SECONDS),
        default=None,
        metavar="T",
        help=f"also probe every T seconds of play ({MIN_PROBE_EVERY_S:g}..{MAX_SECONDS:g})",
    )
    p.add_argument(
        "--break-seconds",
        type=real_number("--break-seconds", 0.0, MAX_SECONDS),
        default=None,
        help=f"minimum break between levels, 0..{MAX_SECONDS:g} (default: a study's own "
        "[study] breaks, else 10; none with --fast)",
    )
    p.add_argument(
        "--seed",
        type=seed_int("--seed"),
        default=None,
        help="master seed of the study, 0..2**63-1 (default 2021; a study file's own "
        "master_seed with --study)",
    )
    p.add_argument(
        "--fast",
        dest="paced",
        action="store_false",
        help="--agent bot/model only: play as fast as the machine allows instead of at 60 Hz, "
        "with no breaks (the recorded ticks are the same; frame timing is not measured)",
    )
    add_model_options(p, renamed=("--model",), applies="with --agent model")
    p.add_argument(
        "--protocol",
        default=None,
        help="protocol file with the participant texts (default: protocol.md)",
    )
    p.add_argument(
        "--screenshot-dir",
        type=output_dir("--screenshot-dir"),
        default=None,
        help="where F12 (and --auto-screenshots) save PNGs",
    )
    p.add_argument(
        "--auto-screenshots",
        action="store_true",
        help="save screenshots of consent, gameplay, a marked zone and a probe",
    )
    add_db_argument(p)
    p.set_defaults(func=cmd_play)


def cmd_play(args: argparse.Namespace) -> int:
    from soclab.cli.database import open_db
    from soclab.experiment.session import run_session, summary_line
    from soclab.experiment.session_setup import PlayOptions, check_options

    opts = PlayOptions(
        participant=args.participant,
        pilot=args.pilot,
        levels=[s for s in args.levels.split(",") if s] if args.levels else None,
        agent=args.agent,
        practice=args.practice,
        scale=args.scale,
        probe_every=args.probe_every,
        break_seconds=args.break_seconds,
        master_seed=args.seed,  # None: 2021, or the study's own master_seed
        model_k=args.k,
        model_threshold=args.threshold,
        model_baseline=args.baseline,
        protocol=args.protocol,
        screenshot_dir=args.screenshot_dir,
        auto_screenshots=args.auto_screenshots,
        study=args.study,
        paced=args.paced,
    )
    check_options(opts)  # a wrong option is one line before any database is touched
    # The study's database, or one line naming the file it would create: never a
    # second pilot database because the command was started in another folder.
    opts.db = open_db(args, write=True, create_implicit=False)
    if opts.agent != "keyboard" and not os.environ.get("DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    from soclab.data.faults import StorageFault

    try:
        result = run_session(opts)
    except StorageFault as exc:  # one line: what failed, where the rescue file is, what is marked
        print(f"soclab: error: {exc}", file=sys.stderr)
        return 1
    print(summary_line(result, opts), file=sys.stderr if result else sys.stdout)
    return result
