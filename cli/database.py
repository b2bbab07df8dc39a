"""How a command opens its database: once, at its start, saying which one on stderr.

Every command that touches a database calls :func:`open_db` before its work; the
returned :class:`~soclab.data.database.Database` is what it passes down to readers,
the recorder, export, fit and report. The line ``soclab: database: URL (participants'
database, from SOURCE)`` goes to stderr (the password masked), never into ``--json``
output on stdout.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from soclab.data.database import Database

# The purposes of data.database, spelled here so that loading the command line does not
# load SQLAlchemy (tests check they agree with it).
PARTICIPANTS = "participants"
SIMULATIONS = "simulations"


def add_into_participants_option(parser: argparse.ArgumentParser) -> None:
    """``--into-participants-db`` on a command that records simulations."""
    parser.add_argument(
        "--into-participants-db",
        action="store_true",
        help="record into the participants' database instead of the simulations' one "
        "(an explicit --db is used as given either way)",
    )


def simulation_purpose(args: argparse.Namespace) -> str:
    """Where a simulating command records: the simulations' database unless told otherwise."""
    return PARTICIPANTS if getattr(args, "into_participants_db", False) else SIMULATIONS


def announce(database: Database) -> None:
    """The start line naming the database (stderr; the password masked)."""
    sys.stderr.write(f"soclab: database: {database.describe()}\n")
    sys.stderr.flush()


def open_db(
    args: argparse.Namespace,
    *,
    purpose: str = PARTICIPANTS,
    write: bool = False,
    create_implicit: bool = True,
) -> Database:
    """Open the command's database (``--db`` > environment > project file > default).

    Runs the checks (:func:`soclab.data.database.open_database`), then prints the
    start line; a problem is instead the one error line, which names the database.
    """
    from soclab.data.database import open_database

    return open_database(
        getattr(args, "db", None),
        purpose=purpose,
        write=write,
        create_implicit=create_implicit,
        announce=announce,
    )


def open_simulations_if_any(args: argparse.Namespace, people: Database) -> Database | None:
    """The simulations' database for reading beside ``people``, if it exists and differs.

    None with an explicit ``--db`` (then that one database holds everything the
    command reads), when no simulation was recorded yet, or when the project file
    names one database for both.
    """
    from soclab.data.database import Database, locate

    if getattr(args, "db", None):
        return None
    where = Database.at(locate(None, purpose=SIMULATIONS))
    if where.url == people.url or not where.exists():
        return None
    where.check_readable()
    announce(where)
    return where


__all__ = [
    "open_simulations_if_any",
    "add_into_participants_option",
    "announce",
    "open_db",
    "simulation_purpose",
]
