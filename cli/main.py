"""The ``soclab`` command line (docs/design.md §8).

Each module of ``soclab.cli`` adds its subcommands through an ``add_parser(subparsers)``
function; this one wires them together. Bad input anywhere raises
:class:`~soclab.common.errors.BadInput`; here it becomes one line on stderr and exit
status 2, and argparse's own usage errors are folded into one line as well.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from soclab.cli import analysis, bench, data, levels, model, play
from soclab.common import pipes, signals
from soclab.common.cliutil import OneLineParser
from soclab.common.errors import BadInput


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="soclab",
        description="Human-vs-model experiments on the sense of control in the Moonlander task.",
    )
    parser.add_argument(
        "--db",
        default=None,
        help="database URL (default: $SOCLAB_DB, else the project file soclab.toml found "
        "upward, else data/soclab.sqlite here; simulations: their own database)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    # in the order of the data flow: levels, model, analysis, the app, the database, bench
    for module in (levels, model, analysis, play, data, bench):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Output piped into a reader that stops early (`| head`) ends quietly (common/pipes.py).
    return pipes.quiet_on_broken_pipe(lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> int:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # A subcommand's checks of several options together (set_defaults(checks=...))
        # run here, after parsing and before any work, like the argument types.
        for check in getattr(args, "checks", ()):
            check(args)
        # SIGINT, SIGTERM and SIGHUP all unwind the command like Ctrl-C (common/signals.py).
        with signals.handling_signals():
            return int(args.func(args) or 0)
    except BadInput as exc:
        sys.stderr.write(f"soclab: error: {exc}\n")
        return 2
    except signals.Terminated as exc:
        sys.stderr.write(f"soclab: {exc.message}\n")
        return exc.exit_status
    except KeyboardInterrupt:
        sys.stderr.write("soclab: interrupted\n")
        return 130
    except Exception:
        # A worker killed by the same signal can surface first (a broken pool); the
        # signal is still the reason the command stopped.
        if (signum := signals.received()) is None:
            raise
        stopped = signals.Terminated(signum)
        sys.stderr.write(f"soclab: {stopped.message}\n")
        return stopped.exit_status


if __name__ == "__main__":
    raise SystemExit(main())
