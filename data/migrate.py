"""Schema versions: Alembic migrations run programmatically, and version checks.

The migration scripts ship inside the package (``data/migrations``), so no
``alembic.ini`` is needed in the working directory. ``data/alembic.ini`` exists
for people who prefer the ``alembic`` command (``alembic -c data/alembic.ini
upgrade head``).

Upgrades take a lock first, so that two stations starting at once on an empty
database do not both create the schema: a transaction-scoped advisory lock on
PostgreSQL, ``BEGIN IMMEDIATE`` (the write lock) on SQLite. All steps of one
upgrade share that transaction.

On SQLite, foreign keys are switched off for the migration's connection before its
transaction begins (:func:`foreign_keys_off`): some revisions must rebuild a table
to change a CHECK constraint, and dropping the old parent table with foreign keys
on would cascade-delete its children. This is SQLite's documented procedure for
schema changes; a revision that rebuilds runs ``PRAGMA foreign_key_check``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from soclab.common.errors import BadInput
from soclab.data.db import describe_error, display_url, is_sqlite, sqlite_path
from soclab.data.schema import TABLES
from sqlalchemy import Connection, Engine, inspect, text
from sqlalchemy.engine import URL

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
#: Key of the PostgreSQL advisory lock that serialises schema upgrades.
PG_LOCK_KEY = 5_031_900_315


def alembic_config() -> Config:
    """An Alembic config pointing at the shipped migration scripts."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    return cfg


def script_directory() -> ScriptDirectory:
    """The shipped migration scripts."""
    return ScriptDirectory.from_config(alembic_config())


def head_revision() -> str:
    """The newest schema revision this software knows."""
    head = script_directory().get_current_head()
    assert head is not None, "no migration scripts shipped"
    return head


def known_revisions() -> set[str]:
    """Every schema revision this software knows."""
    return {rev.revision for rev in script_directory().walk_revisions()}


def current_revision(conn: Connection) -> str | None:
    """The database's schema revision, or None when it has none (an empty database)."""
    return MigrationContext.configure(conn).get_current_revision()


@contextlib.contextmanager
def foreign_keys_off(conn: Connection) -> Iterator[None]:
    """SQLite: foreign keys off on ``conn`` (outside any transaction), back on after."""
    if conn.dialect.name != "sqlite":
        yield
        return
    raw = conn.connection.dbapi_connection
    assert raw is not None
    raw.execute("PRAGMA foreign_keys = OFF")  # a no-op inside a transaction: none is open
    try:
        yield
    finally:
        raw.execute("PRAGMA foreign_keys = ON")


def take_lock(conn: Connection) -> None:
    """Serialise schema changes across processes (call inside a transaction)."""
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": PG_LOCK_KEY})
    # SQLite: the caller's connection uses BEGIN IMMEDIATE and holds the write lock.


def prepare_target(url: URL) -> None:
    """Create the directory of a SQLite file on first use; ``BadInput`` if impossible."""
    if not is_sqlite(url):
        return
    path = sqlite_path(url)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(
            f"database {path}: cannot create directory {path.parent}: {exc.strerror or exc}"
        ) from None


@dataclass(frozen=True)
class SchemaState:
    """Where a database stands relative to this software's migrations."""

    current: str | None
    head: str
    foreign_tables: tuple[str, ...]

    @property
    def empty(self) -> bool:
        """No soclab schema yet (it may hold unrelated tables)."""
        return self.current is None

    @property
    def up_to_date(self) -> bool:
        return self.current == self.head


def schema_state(conn: Connection) -> SchemaState:
    """Read the revision and look for soclab tables in an unversioned database."""
    current = current_revision(conn)
    clashing: tuple[str, ...] = ()
    if current is None:
        existing = set(inspect(conn).get_table_names())
        clashing = tuple(t for t in TABLES if t in existing)
    return SchemaState(current=current, head=head_revision(), foreign_tables=clashing)


def check_state(state: SchemaState, where: str) -> None:
    """Raise ``BadInput`` if the schema is from a newer soclab or not soclab's at all."""
    if state.current is not None and state.current not in known_revisions():
        raise BadInput(
            f"database {where} is at schema revision {state.current}, which is newer than "
            f"this soclab (head {state.head}); upgrade soclab before recording"
        )
    if state.current is None and state.foreign_tables:
        raise BadInput(
            f"database {where} has tables {', '.join(state.foreign_tables)} but no soclab "
            "schema version; it is not a soclab database"
        )


def upgrade(engine: Engine, revision: str = "head") -> tuple[str | None, str | None]:
    """Upgrade the schema to ``revision``; returns (before, after) revisions."""
    return _migrate(engine, revision, up=True)


def downgrade(engine: Engine, revision: str = "base") -> tuple[str | None, str | None]:
    """Downgrade the schema to ``revision`` (``"base"`` drops every soclab table)."""
    return _migrate(engine, revision, up=False)


def _migrate(
    engine: Engine, revision: str, *, up: bool, only_if_empty: bool = False
) -> tuple[str | None, str | None]:
    """Run Alembic under the migration lock; the state is read again once locked.

    ``only_if_empty``: build an empty database, but refuse (``BadInput``) to touch
    one at an older revision (recording never upgrades behind the user's back).
    """
    where = display_url(engine.url)
    try:
        with engine.connect() as conn, foreign_keys_off(conn):
            conn.execution_options(sqlite_immediate=True)
            with conn.begin():
                take_lock(conn)
                state = schema_state(conn)
                check_state(state, where)
                if only_if_empty and not state.empty:
                    if not state.up_to_date:
                        raise BadInput(
                            f"database {where} is at schema revision {state.current}, older "
                            f"than this soclab (head {state.head}); run "
                            f"`soclab db upgrade --db {where}` first"
                        )
                    return state.current, state.current  # another station built it
                cfg = alembic_config()
                cfg.attributes["connection"] = conn
                if up:
                    command.upgrade(cfg, revision)
                else:
                    command.downgrade(cfg, revision)
                after = current_revision(conn)
    except BadInput:
        raise
    except Exception as exc:  # driver errors: unreachable, read-only, disk full…
        if _is_db_error(exc):
            raise BadInput(f"database {where}: {describe_error(exc)}") from None
        raise
    return state.current, after


def ensure_schema(engine: Engine, *, upgrade_empty: bool = True) -> SchemaState:
    """Check the schema version before recording; build it in an empty database.

    A database at an older revision is not upgraded behind the user's back (other
    stations may still run the old soclab): ``soclab db upgrade`` does that. The
    common case (up to date) takes no lock; anything else is decided under the
    migration lock, because another station may be building the schema right now.
    """
    where = display_url(engine.url)
    try:
        with engine.connect() as conn:
            state = schema_state(conn)
            conn.rollback()
    except Exception as exc:
        if _is_db_error(exc):
            raise BadInput(f"database {where}: {describe_error(exc)}") from None
        raise
    if state.up_to_date:
        return state
    if state.current is not None:
        check_state(state, where)  # a newer revision: refuse without waiting for a lock
    if not upgrade_empty:
        check_state(state, where)
        if state.empty:
            raise BadInput(f"database {where} has no soclab schema (run `soclab db init`)")
    _migrate(engine, "head", up=True, only_if_empty=True)
    return SchemaState(current=head_revision(), head=state.head, foreign_tables=())


def _is_db_error(exc: BaseException) -> bool:
    from sqlalchemy.exc import DBAPIError, OperationalError

    return isinstance(exc, (DBAPIError, OperationalError, OSError))
