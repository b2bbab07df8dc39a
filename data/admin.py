"""Database administration behind ``soclab db init`` and ``soclab db upgrade``.

``init`` also creates a missing PostgreSQL database (connecting to the server's
``postgres`` maintenance database with the same credentials), so a lab can point
a fresh server at soclab and go. Both map every problem to ``BadInput``.
"""

from __future__ import annotations

from soclab.common.errors import BadInput
from soclab.data.database import Database, locate
from soclab.data.db import describe_error, display_url, is_sqlite, make_engine, sqlite_path
from soclab.data.migrate import prepare_target, upgrade
from soclab.data.preflight import check_writable
from sqlalchemy import text
from sqlalchemy.engine import URL
from sqlalchemy.exc import DBAPIError


def _located(db: Database | str | None) -> URL:
    """The address of ``db`` (a URL or None is located, not opened: it may not exist yet)."""
    return (db if isinstance(db, Database) else Database.at(locate(db))).url


def init_database(db: Database | str | None = None) -> tuple[str, str | None, str | None]:
    """Create the database if needed and upgrade it to head: (url, before, after)."""
    parsed = _located(db)
    prepare_target(parsed)
    if not is_sqlite(parsed):
        _create_pg_database_if_missing(parsed)
    return _upgrade(parsed)


def upgrade_database(db: Database | str | None = None) -> tuple[str, str | None, str | None]:
    """Upgrade an existing (or empty) database to head: (url, before, after)."""
    parsed = _located(db)
    prepare_target(parsed)
    return _upgrade(parsed)


def _upgrade(parsed: URL) -> tuple[str, str | None, str | None]:
    if is_sqlite(parsed):
        check_writable(parsed)  # a read-only file is not a corrupt one
    if is_sqlite(parsed) and sqlite_path(parsed).exists():
        from soclab.data.overview import sqlite_integrity

        found = sqlite_integrity(str(sqlite_path(parsed)), quick=True, limit=1)
        if found:  # migrating a damaged file would only spread the damage
            raise BadInput(
                f"database {display_url(parsed)} is corrupt ({found[0]}); "
                "see `soclab db check`, restore a backup"
            )
    engine = make_engine(parsed)
    try:
        before, after = upgrade(engine)
    finally:
        engine.dispose()
    return display_url(parsed), before, after


def _create_pg_database_if_missing(parsed: URL) -> None:
    name = parsed.database
    if not name:
        raise BadInput(f"database URL {display_url(parsed)} names no database")
    engine = make_engine(parsed)
    try:
        with engine.connect():
            return  # it exists
    except DBAPIError as exc:
        if "does not exist" not in str(exc.orig):
            raise BadInput(f"database {display_url(parsed)}: {describe_error(exc)}") from None
    finally:
        engine.dispose()
    admin = make_engine(parsed.set(database="postgres"))
    try:
        with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            quoted = '"' + name.replace('"', '""') + '"'
            conn.execute(text(f"CREATE DATABASE {quoted}"))
    except DBAPIError as exc:
        raise BadInput(
            f"database {display_url(parsed)} does not exist and cannot be created: "
            f"{describe_error(exc)}"
        ) from None
    finally:
        admin.dispose()
