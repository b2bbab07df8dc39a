"""Check a database for recording, or fail with one clear line *before* anyone plays.

:func:`open_for_recording` takes a :class:`data.database.Database` (its address
parsed once, by :func:`data.database.open_database`), connects, checks (or builds)
the schema and proves that a write works; :func:`open_for_reading` checks it for
analysis. Every problem a user can cause becomes
``common.errors.BadInput`` naming the database and the problem: a malformed or
unsupported URL, an unreachable server, a missing database, a schema from a
newer soclab, a read-only file or directory, a (nearly) full disk.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from typing import Protocol

from soclab.common import signals
from soclab.common.errors import BadInput
from soclab.data.db import describe_error, display_url, is_sqlite, sqlite_path
from soclab.data.migrate import check_state, ensure_schema, prepare_target, schema_state
from soclab.data.schema import Participant
from sqlalchemy import Engine, insert
from sqlalchemy.engine import URL
from sqlalchemy.exc import DBAPIError


class Database(Protocol):
    """What the checks need of a :class:`data.database.Database`: its parsed address and engine."""

    @property
    def url(self) -> URL: ...

    @property
    def engine(self) -> Engine: ...


#: Refuse to start recording with less free space than this next to a SQLite file.
MIN_FREE_BYTES = 50 * 1024 * 1024


def open_for_recording(
    db: Database,
    *,
    upgrade_empty: bool = True,
    min_free_bytes: int = MIN_FREE_BYTES,
) -> Engine:
    """Connect, check the schema and try a write; ``BadInput`` on any problem."""
    parsed = db.url
    prepare_target(parsed)
    if is_sqlite(parsed):
        check_writable(parsed)
        _check_free_space(parsed, min_free_bytes)
    engine = db.engine
    try:
        # A signal while the schema is built waits for it (common/signals.py): raised
        # inside SQLAlchemy's or Alembic's callbacks it could be swallowed.
        with signals.deferred():
            ensure_schema(engine, upgrade_empty=upgrade_empty)
            probe_write(engine)
    except BaseException:
        engine.dispose()
        raise
    return engine


def open_for_reading(db: Database) -> Engine:
    """Connect for analysis: never creates or migrates anything."""
    parsed = db.url
    where = display_url(parsed)
    if is_sqlite(parsed) and not sqlite_path(parsed).exists():
        raise BadInput(f"database {where}: no such file")
    engine = db.engine
    try:
        with engine.connect() as conn:
            state = schema_state(conn)
        check_state(state, where)
        if state.empty:
            raise BadInput(f"database {where} has no soclab schema (run `soclab db init`)")
    except DBAPIError as exc:
        engine.dispose()
        raise BadInput(f"database {where}: {describe_error(exc)}") from None
    except BaseException:
        engine.dispose()
        raise
    return engine


def probe_write(engine: Engine) -> None:
    """Insert a throw-away row and roll it back: proves permissions and space for a write."""
    where = display_url(engine.url)
    try:
        with engine.connect() as conn:
            conn.execution_options(sqlite_immediate=True)
            with conn.begin() as tx:
                conn.execute(
                    insert(Participant).values(code=f"~probe-{uuid.uuid4().hex[:8]}", kind="model")
                )
                tx.rollback()
    except (DBAPIError, OSError) as exc:
        raise BadInput(f"database {where}: cannot write: {describe_error(exc)}") from None


def check_writable(url: URL) -> None:
    """SQLite says only "unable to open database file"; find out what is wrong."""
    path = sqlite_path(url)
    try:
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError as exc:
        raise BadInput(
            f"database {path}: directory {path.parent} is not writable "
            f"({exc.strerror or exc}); SQLite needs it for its journal"
        ) from None
    if path.exists():
        try:
            os.close(os.open(path, os.O_RDWR))
        except OSError as exc:
            raise BadInput(
                f"database {path}: file is not writable ({exc.strerror or exc})"
            ) from None


def _check_free_space(url: URL, min_free_bytes: int) -> None:
    path = sqlite_path(url)
    try:
        free = shutil.disk_usage(path.parent).free
    except OSError as exc:
        raise BadInput(f"database {path}: cannot inspect {path.parent}: {exc}") from None
    if free < min_free_bytes:
        raise BadInput(
            f"database {path}: disk full: only {free / 2**20:.1f} MB free in {path.parent} "
            f"(need at least {min_free_bytes / 2**20:.0f} MB)"
        )
