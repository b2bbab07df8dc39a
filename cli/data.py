"""The ``soclab db`` command: init, upgrade, export, check, verify, rescue, sessions, runs.

``cli/main.py`` calls :func:`add_parser` with its subparsers. Each handler
returns an exit status and lets ``common.errors.BadInput`` propagate, which the
top-level CLI turns into one line on stderr and exit status 2.

Every subcommand accepts ``--db URL``; it overrides a ``--db`` given before the
command (``soclab --db URL db init``), which in turn overrides ``$SOCLAB_DB`` and the
project file (``soclab.toml``). ``--simulations`` acts on the simulations' database
instead of the participants' one. Each prints the database it uses on stderr first.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from soclab.common.cliutil import OneLineParser, output_dir, positive_int
from soclab.common.errors import BadInput

if TYPE_CHECKING:
    from soclab.data.database import Database


def _add_db_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db",
        metavar="URL",
        default=argparse.SUPPRESS,  # keep a --db given to the top-level parser
        help="database URL (default: $SOCLAB_DB, else soclab.toml found upward, else "
        "data/soclab.sqlite in the working dir)",
    )
    parser.add_argument(
        "--simulations",
        action="store_true",
        default=argparse.SUPPRESS,
        help="the simulations' database (paper, simulate, replay --model) instead",
    )


def _database(args: argparse.Namespace, *, write: bool = False, check: bool = True) -> Database:
    """The database this subcommand acts on, announced on stderr; ``check=False``:
    located and parsed only (init, upgrade and check look at it themselves)."""
    from soclab.cli.database import announce, open_db
    from soclab.data.database import PARTICIPANTS, SIMULATIONS, Database, locate

    purpose = SIMULATIONS if getattr(args, "simulations", False) else PARTICIPANTS
    if check:
        return open_db(args, purpose=purpose, write=write)
    database = Database.at(locate(getattr(args, "db", None), purpose=purpose))
    announce(database)
    return database


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``db init | upgrade | export`` on the top-level CLI's subparsers."""
    db = subparsers.add_parser(
        "db", help="create, upgrade or export the database", description=__doc__.split("\n")[0]
    )
    _add_db_option(db)
    sub = db.add_subparsers(
        dest="db_command",
        metavar="{init,upgrade,export,check,verify,rescue,sessions,runs}",
        required=True,
    )

    p = sub.add_parser("init", help="create the database (if needed) and build the schema")
    _add_db_option(p)
    p.add_argument(
        "--project",
        action="store_true",
        help="also write soclab.toml here naming this database (and the simulations' one), "
        "so every command started in this folder or below it uses them; written anyway "
        "when no database was chosen and there is no project file",
    )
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

    p = sub.add_parser("check", help="integrity check of the database (exit 1 on a problem)")
    _add_db_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "verify",
        help="check a session's digest and its runs' frame checksums (exit 1 on a problem)",
    )
    p.add_argument("session", metavar="SESSION", help="session id or uuid (see db sessions)")
    _add_db_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("rescue", help="restore a rescue file into the database (idempotent)")
    p.add_argument("file", metavar="FILE", help="a soclab-rescue/rescue-*.json file")
    _add_db_option(p)
    p.set_defaults(func=cmd_rescue)

    p = sub.add_parser("sessions", help="list the sessions")
    _add_db_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=cmd_sessions)

    p = sub.add_parser("runs", help="list the runs (their ids are what replay takes)")
    _add_db_option(p)
    p.add_argument(
        "--session", metavar="N", type=positive_int("--session"), default=None,
        help="only this session's runs",
    )  # fmt: skip
    p.add_argument("--participant", metavar="P", default=None, help="only this participant's")
    p.add_argument(
        "--kind", choices=("human", "bot", "model"), default=None,
        help="only runs of this participant kind",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=cmd_runs)


def cmd_init(args: argparse.Namespace) -> int:
    """``soclab db init``: create the database if it is missing and build the schema;
    write ``soclab.toml`` with ``--project``, or when no database was chosen at all."""
    from pathlib import Path

    from soclab.data import project
    from soclab.data.admin import init_database

    database = _database(args, check=False)
    names = _project_names(database) if args.project or database.implicit else None
    where, before, after = init_database(database)
    state = "created schema" if before is None else "schema already present"
    print(f"{where}: {state}, revision {after}")
    if names is not None:
        path = project.write(Path.cwd(), *names)
        print(f"{path}: this folder's study uses {where}")
    return 0


def _project_names(database: Database) -> tuple[str, str] | None:
    """The participants' and simulations' addresses a new soclab.toml here would name;
    None when a project file governs this folder already and nothing was chosen.
    Checked before anything is built: a file there already, or a password, is BadInput."""
    from pathlib import Path

    from soclab.data import project
    from soclab.data.database import DEFAULT_SIM_RELATIVE, PARTICIPANTS, beside, locate

    if project.find() is not None and database.implicit:
        return None
    if (Path.cwd() / project.FILE_NAME).exists():
        raise BadInput(
            f"--project: {Path.cwd() / project.FILE_NAME} exists already; edit it to change "
            "the databases"
        )
    if database.url.password is not None:
        raise BadInput(
            f"--project: soclab.toml would hold the password of {database.display_url}; "
            "give the password through PGPASSWORD or ~/.pgpass and the URL without it"
        )
    url = database.url.render_as_string(hide_password=False)
    if database.purpose == PARTICIPANTS:
        sims = beside(url) or f"sqlite:///{(Path.cwd() / DEFAULT_SIM_RELATIVE).resolve()}"
        return url, sims
    return locate(None, purpose=PARTICIPANTS).url, url


def cmd_upgrade(args: argparse.Namespace) -> int:
    """``soclab db upgrade``: migrate the schema to the newest revision."""
    from soclab.data.admin import upgrade_database

    where, before, after = upgrade_database(_database(args, check=False))
    if before == after:
        print(f"{where}: already at revision {after}")
    else:
        print(f"{where}: upgraded {before or 'empty'} -> {after}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``soclab db export``: write every table and a per-run summary to ``--out``."""
    from soclab.data.export import export

    written = export(_database(args), args.out, args.format)
    for name, path in written.items():
        print(f"{name}: {path}")
    return 0


def _json(doc: object) -> None:
    import json

    print(json.dumps(doc, indent=2, default=str))


def cmd_check(args: argparse.Namespace) -> int:
    """``soclab db check``: 0 sound, 1 problems found (listed), 2 cannot be opened."""
    from soclab.data.overview import check_database

    doc = check_database(_database(args, check=False))
    if args.json:
        _json(doc | {"ok": not doc["problems"]})
    elif doc["problems"]:
        for line in doc["problems"]:
            print(f"{doc['database']}: {line}", file=sys.stderr)
    else:
        print(f"{doc['database']}: ok ({', '.join(doc['checked'])})")
    return 1 if doc["problems"] else 0


def cmd_verify(args: argparse.Namespace) -> int:
    """``soclab db verify SESSION``: 0 intact, 1 something differs (named), 2 bad input."""
    from soclab.data.integrity import verify_session

    database = _database(args)
    check = verify_session(database.engine, str(args.session).strip(), database.display_url)
    if args.json:
        _json(check.as_dict())
    elif check.ok:
        n = sum(r.n_frames_found for r in check.runs)
        print(
            f"session {check.session_id} ({check.participant_code}, {check.status}): intact; "
            f"digest {str(check.digest_stored)[:16]}…, {len(check.runs)} runs, {n} frames "
            "as recorded"
        )
    else:
        for line in check.problems:
            print(f"soclab: {line}", file=sys.stderr)
    return 0 if check.ok else 1


def cmd_rescue(args: argparse.Namespace) -> int:
    """``soclab db rescue FILE``: put a rescue file's rows into the database, once."""
    from soclab.data.rescue import restore

    counts = restore(args.file, _database(args, write=True))
    if counts["already_restored"]:
        print(f"{args.file}: already restored (event {counts['event_id']}); nothing to do")
    else:
        parts = ", ".join(
            f"{counts[k]} {k}" for k in ("frame", "model_frame", "event", "probe_response", "runs")
        )
        print(f"{args.file}: restored {parts}")
    return 0


def cmd_sessions(args: argparse.Namespace) -> int:
    """``soclab db sessions``: one line per session."""
    from soclab.data.overview import format_table, session_rows

    rows = session_rows(_database(args))
    if args.json:
        _json(rows)
    else:
        print(format_table(rows, "no sessions"))
    return 0


def cmd_runs(args: argparse.Namespace) -> int:
    """``soclab db runs [--session N] [--participant P] [--kind K]``: one line per run."""
    from soclab.data.overview import format_table, run_rows

    rows = run_rows(_database(args), args.participant, session=args.session, kind=args.kind)
    if args.json:
        _json(rows)
    else:
        print(format_table(rows, "no runs"))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry (``python -m soclab.cli.data db init``), mapping ``BadInput`` to exit 2."""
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
