"""The ``soclab db`` command: ``init``, ``upgrade`` and ``export``.

``experiment/cli.py`` calls :func:`add_parser` with its subparsers. Each handler
returns an exit status and lets ``levels.errors.BadInput`` propagate, which the
top-level CLI turns into one line on stderr and exit status 2.

Every subcommand accepts ``--db URL``; it overrides a ``--db`` given before the
command (``soclab --db URL db init``), which in turn overrides ``$SOCLAB_DB``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from soclab.common.cliutil import OneLineParser, output_dir
from soclab.common.errors import BadInput


def _add_db_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db",
        metavar="URL",
        default=argparse.SUPPRESS,  # keep a --db given to the top-level parser
        help="database URL (default: $SOCLAB_DB, else data/soclab.sqlite in the working dir)",
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``db init | upgrade | export`` on the top-level CLI's subparsers."""
    db = subparsers.add_parser(
        "db", help="create, upgrade or export the database", description=__doc__.split("\n")[0]
    )
    _add_db_option(db)
    sub = db.add_subparsers(dest="db_command", metavar="{init,upgrade,export}", required=True)

    p = sub.add_parser("init", help="create the database (if needed) and build the schema")
    _add_db_option(p)
    p.set_defaults(func=cmd_init)

    p = sub.add_parser("upgrade", help="upgrade the schema to this soclab's version")
    _add_db_option(p)
    p.set_defaults(func=cmd_upgrade)

    p = sub.add_parser("export", help="write tidy tables (one file per table) for analysis")
    _add_db_option(p)
    p.add_argument("--format", choices=("csv", "parquet"), default="csv")
    p.add_argument(
        "--out",
        metavar="DIR",
        type=output_dir("--out"),
        default="out/export",
        help="default: out/export",
    )
    p.set_defaults(func=cmd_export)


def cmd_init(args: argparse.Namespace) -> int:
    """``soclab db init``: create the database if it is missing and build the schema."""
    from soclab.data.admin import init_database

    where, before, after = init_database(getattr(args, "db", None))
    state = "created schema" if before is None else "schema already present"
    print(f"{where}: {state}, revision {after}")
    return 0


def cmd_upgrade(args: argparse.Namespace) -> int:
    """``soclab db upgrade``: migrate the schema to the newest revision."""
    from soclab.data.admin import upgrade_database

    where, before, after = upgrade_database(getattr(args, "db", None))
    if before == after:
        print(f"{where}: already at revision {after}")
    else:
        print(f"{where}: upgraded {before or 'empty'} -> {after}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``soclab db export``: write every table and a per-run summary to ``--out``."""
    from soclab.data.export import export

    written = export(getattr(args, "db", None), args.out, args.format)
    for name, path in written.items():
        print(f"{name}: {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry (``python -m data.cli db init``), mapping ``BadInput`` to exit 2."""
    parser = OneLineParser(prog="soclab")
    parser.add_argument("--db", metavar="URL", default=None)
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except BadInput as exc:
        print(f"soclab: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
