"""Database addresses and connection settings.

Which database a command uses (``--db``, ``$SOCLAB_DB``, the project file
``soclab.toml``, the default ``data/soclab.sqlite``) is decided by
:func:`data.database.locate`; this module parses an address and makes engines.

Accepted forms: ``sqlite:///relative.sqlite``, ``sqlite:////abs/path.sqlite``, a
bare path ending in ``.sqlite``/``.sqlite3``/``.db``, and PostgreSQL as
``postgresql+psycopg://user@host:port/db``. ``postgresql://`` and ``postgres://``
are rewritten to the psycopg 3 driver. Anything else is ``BadInput``.

SQLite connections run in WAL mode (readers never block the writer), with
foreign keys on, a 30 s busy timeout and ``synchronous=NORMAL`` (a committed
transaction survives the process being killed; only a power cut can lose the
last commits). pysqlite's own transaction handling is switched off so that
SQLAlchemy's BEGIN/COMMIT are real, DDL included; a connection whose execution
options carry ``sqlite_immediate=True`` begins with ``BEGIN IMMEDIATE`` and so
holds the write lock from its first statement (the writer and migrations use it).

A SQLite file that cannot be written (a read-only file system, a write-protected
file or folder: :func:`sqlite_read_only`) is opened read-only and immutable, so
reading commands work on it and writing ones fail with "not writable", never with
"unable to open database file" read as a corrupt file.
"""

from __future__ import annotations

import os
import re
import sqlite3
import tempfile
from pathlib import Path
from typing import Any

from soclab.common.errors import BadInput
from soclab.data.jsonutil import dumps_json
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError

ENV_VAR = "SOCLAB_DB"
DEFAULT_RELATIVE = Path("data") / "soclab.sqlite"
SQLITE_SUFFIXES = (".sqlite", ".sqlite3", ".db")
BUSY_TIMEOUT_S = 30.0
PG_CONNECT_TIMEOUT_S = 5


def default_url() -> str:
    """The embedded default: ``data/soclab.sqlite`` under the current directory."""
    return f"sqlite:///{(Path.cwd() / DEFAULT_RELATIVE).resolve()}"


def parse_url(url: str) -> URL:
    """Parse and normalise ``url`` or raise ``BadInput`` (:class:`data.database.Database` calls it)."""
    text = url.strip()
    if "://" not in text:
        if text.lower().endswith(SQLITE_SUFFIXES):
            return make_url(f"sqlite:///{Path(text).expanduser().resolve()}")
        raise BadInput(
            f"database URL {display_url(text)!r} is malformed: expected sqlite:///FILE.sqlite, "
            "FILE.sqlite or postgresql://user@host:port/db"
        )
    try:
        parsed = make_url(text)
        parsed.port  # noqa: B018 - make_url parses lazily; a bad port fails here
    except (ArgumentError, ValueError) as exc:
        raise BadInput(
            f"database URL {display_url(text)!r} is malformed: {_one_line(exc)}"
        ) from None
    backend, _, driver = parsed.drivername.partition("+")
    if backend in ("postgresql", "postgres"):
        if driver not in ("", "psycopg"):
            raise BadInput(
                f"database URL {display_url(parsed)} uses driver {driver!r}; "
                "soclab connects to PostgreSQL through psycopg 3 (postgresql+psycopg://)"
            )
        return parsed.set(drivername="postgresql+psycopg")
    if backend == "sqlite":
        if driver not in ("", "pysqlite"):
            raise BadInput(
                f"database URL {display_url(parsed)} uses unknown SQLite driver {driver!r}"
            )
        if not parsed.database or parsed.database == ":memory:":
            raise BadInput(
                f"database URL {display_url(text)!r} is an in-memory SQLite database; "
                "soclab records from a writer thread and needs a file (sqlite:///FILE.sqlite)"
            )
        path = Path(parsed.database).expanduser()
        return parsed.set(drivername="sqlite", database=str(path.resolve()))
    raise BadInput(
        f"database URL {display_url(parsed)} is not supported: "
        "use sqlite:///FILE.sqlite or postgresql://user@host:port/db"
    )


def display_url(url: URL | str) -> str:
    """The URL as it may be printed: the password is masked.

    Also for text that does not parse as a URL (error messages about a malformed
    address print it too): anything between ``user:`` and the last ``@`` of the
    authority is masked as ``***``.
    """
    if isinstance(url, str):
        try:
            parsed = make_url(url)
            return parsed.render_as_string(hide_password=True)
        except (ArgumentError, ValueError, TypeError):
            return _PASSWORD_IN_TEXT.sub(r"\1***@", url)
    return url.render_as_string(hide_password=True)


#: ``scheme://user:password@`` in free text; the password part may hold anything but '/'.
_PASSWORD_IN_TEXT = re.compile(r"(://[^:/@\s]*:)[^/\s]*@")


def is_sqlite(url: URL) -> bool:
    """Whether ``url`` (as returned by :func:`parse_url`) addresses SQLite."""
    return url.get_backend_name() == "sqlite"


def sqlite_path(url: URL) -> Path:
    """The file behind a SQLite URL."""
    return Path(str(url.database))


def sqlite_read_only(path: Path) -> bool:
    """Whether an existing SQLite file, or its folder (journal, WAL), cannot be written."""
    if not path.exists():
        return False
    try:
        os.close(os.open(path, os.O_RDWR))
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError:
        return True
    return False


def sqlite_ro_uri(path: Path) -> str:
    """The URI that opens a SQLite file read-only, without touching its folder."""
    return f"file:{path}?mode=ro&immutable=1"


def make_engine(url: URL, *, pool_size: int = 5) -> Engine:
    """An engine for ``url`` with soclab's connection settings (see module docstring)."""
    if is_sqlite(url) and sqlite_read_only(sqlite_path(url)):
        uri = sqlite_ro_uri(sqlite_path(url))
        return create_engine(
            url,
            creator=lambda: sqlite3.connect(uri, uri=True, check_same_thread=False, timeout=30),
            json_serializer=dumps_json,
        )
    if is_sqlite(url):
        engine = create_engine(
            url,
            connect_args={"timeout": BUSY_TIMEOUT_S, "check_same_thread": False},
            json_serializer=dumps_json,
        )
        _install_sqlite_hooks(engine)
        return engine
    connect_args: dict[str, Any] = {
        "connect_timeout": PG_CONNECT_TIMEOUT_S,
        "application_name": "soclab",
    }
    return create_engine(
        url,
        connect_args=connect_args,
        pool_pre_ping=True,
        pool_size=pool_size,
        json_serializer=dumps_json,
    )


def _install_sqlite_hooks(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # SQLAlchemy emits BEGIN itself (below)
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        cur.execute("PRAGMA foreign_keys = ON")
        cur.execute("PRAGMA journal_mode = WAL")
        cur.execute("PRAGMA synchronous = NORMAL")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get("sqlite_immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def _one_line(exc: BaseException) -> str:
    """The first meaningful line of an exception message (driver errors are multi-line)."""
    orig = getattr(exc, "orig", None)
    text = str(orig if orig is not None else exc).strip()
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("(Background on this error"):
            return line
    return type(exc).__name__


def describe_error(exc: BaseException) -> str:
    """A short, one-line reason for a driver/OS error, for ``BadInput`` messages."""
    msg = _one_line(exc)
    low = msg.lower()
    if "disk is full" in low or "no space left" in low or "could not extend file" in low:
        return f"disk full ({msg})"
    if "readonly database" in low or "read-only" in low or "permission denied" in low:
        return f"not writable ({msg})"
    if "malformed" in low or "not a database" in low or "database corrupt" in low:
        return f"the file is corrupt ({msg}); see `soclab db check`"
    if "connection refused" in low:
        return f"server unreachable ({msg})"
    return msg


__all__ = [
    "ENV_VAR",
    "default_url",
    "describe_error",
    "display_url",
    "is_sqlite",
    "make_engine",
    "parse_url",
    "sqlite_path",
    "sqlite_read_only",
    "sqlite_ro_uri",
]
