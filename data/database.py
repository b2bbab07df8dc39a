"""One database object per command: located, parsed and checked once, then passed down.

:func:`open_database` finds the address (:func:`locate`), parses it (once), runs the
pre-flight checks (:mod:`data.preflight`: reachable, soclab's schema, writable, space)
and returns a :class:`Database`. Readers (:mod:`data.read`), the recorder, export,
fit, report and replay take that object; a URL string given to them instead is
turned into one by :func:`as_database` at their door.

Where a database is (docs/design.md §6), first match wins:

* participants' data (``play``, ``report``, ``fit``, ``db ...``): ``--db URL``, then
  ``$SOCLAB_DB``, then ``url`` in the project file ``soclab.toml`` found upward from
  the working directory (:mod:`data.project`), then ``data/soclab.sqlite`` under the
  working directory;
* simulations (``paper``, ``simulate``, ``replay --model/--shadow``, ``recover``):
  ``--db URL``, then ``$SOCLAB_SIM_DB``, then ``simulations`` in the project file,
  then a file beside the participants' SQLite file with ``-sim`` added to its name
  (``data/soclab-sim.sqlite``), or ``data/soclab-sim.sqlite`` under the project's (or
  working) folder when the participants' database is a server. Simulations reach the
  participants' database only when a command is told so (``--db``, or its
  ``--into-participants-db`` flag, which locates it as ``purpose="participants"``).

The last step, the default file, is *implicit*: nobody chose it. A command that
records a participant passes ``create_implicit=False``, so that ``play`` started in a
folder without a database refuses with one line instead of starting a second file.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from soclab.common.errors import BadInput
from soclab.data import db as _db
from soclab.data import project
from sqlalchemy import Engine
from sqlalchemy.engine import URL
from sqlalchemy.orm import Session, sessionmaker

PARTICIPANTS = "participants"
SIMULATIONS = "simulations"
PURPOSES = (PARTICIPANTS, SIMULATIONS)
#: Environment variable naming the simulations' database.
SIM_ENV_VAR = "SOCLAB_SIM_DB"
DEFAULT_SIM_RELATIVE = Path("data") / "soclab-sim.sqlite"


@dataclass(frozen=True)
class Location:
    """Where a database is, before it is parsed: the address text and who chose it."""

    url: str
    purpose: str
    source: str
    implicit: bool = False


def locate(
    url: str | None = None, *, purpose: str = PARTICIPANTS, start: Path | None = None
) -> Location:
    """The address of the ``purpose`` database (module docstring); nothing is opened."""
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {PURPOSES}, got {purpose!r}")
    if url is not None and str(url).strip():
        return Location(str(url), purpose, "--db")
    found = project.discover(start)
    if purpose == PARTICIPANTS:
        if env := os.environ.get(_db.ENV_VAR, "").strip():
            return Location(env, purpose, f"${_db.ENV_VAR}")
        if found is not None and found.url is not None:
            return Location(found.url, purpose, f"project file {found.path}")
        return Location(_db.default_url(), purpose, "the default location", implicit=True)
    if env := os.environ.get(SIM_ENV_VAR, "").strip():
        return Location(env, purpose, f"${SIM_ENV_VAR}")
    if found is not None and found.simulations is not None:
        return Location(found.simulations, purpose, f"project file {found.path}")
    people = locate(None, purpose=PARTICIPANTS, start=start)
    near = beside(people.url)
    if near is not None:
        return Location(near, purpose, f"beside the participants' database ({people.source})")
    folder = found.folder if found is not None else (start or Path.cwd())
    path = (folder / DEFAULT_SIM_RELATIVE).resolve()
    return Location(f"sqlite:///{path}", purpose, "the default location", implicit=True)


def beside(url: str) -> str | None:
    """``…/name-sim.sqlite`` for a SQLite address ``…/name.sqlite``; None for a server."""
    text = url.strip()
    if text.startswith("sqlite:///"):
        raw = text[len("sqlite:///") :]
    elif "://" not in text and text.lower().endswith(_db.SQLITE_SUFFIXES):
        raw = text
    else:
        return None
    path = Path(raw).expanduser()
    if not raw or raw == ":memory:":
        return None
    return f"sqlite:///{path.with_name(f'{path.stem}-sim{path.suffix}').resolve()}"


class Database:
    """A parsed, checked database address with its engine, opened once per command.

    ``url`` (normalised SQLAlchemy URL), ``display_url`` (password masked), ``kind``
    (``"sqlite"`` or ``"postgresql"``), ``path`` (the SQLite file), ``engine`` and
    ``sessions`` (an ORM session factory) are made on first use. ``purpose`` and
    ``source`` say which database it is and who chose it (for the start line).
    """

    def __init__(
        self, url: URL, *, purpose: str = PARTICIPANTS, source: str = "--db", implicit: bool = False
    ) -> None:
        self.url = url
        self.purpose = purpose
        self.source = source
        self.implicit = implicit
        self._engine: Engine | None = None
        self._sessions: sessionmaker[Session] | None = None
        self.checked_for_writing = False
        self.checked_for_reading = False

    @classmethod
    def at(cls, location: Location) -> Database:
        """Parse ``location`` (the one place a database address is parsed)."""
        return cls(
            _db.parse_url(location.url),
            purpose=location.purpose,
            source=location.source,
            implicit=location.implicit,
        )

    @property
    def kind(self) -> str:
        return "sqlite" if _db.is_sqlite(self.url) else "postgresql"

    @property
    def display_url(self) -> str:
        return _db.display_url(self.url)

    @property
    def path(self) -> Path | None:
        return _db.sqlite_path(self.url) if self.kind == "sqlite" else None

    def exists(self) -> bool:
        """A SQLite file exists (a server database is taken to; connecting tells)."""
        return self.path is None or self.path.exists()

    @property
    def engine(self) -> Engine:
        if self._engine is None:
            self._engine = _db.make_engine(self.url)
        return self._engine

    @property
    def sessions(self) -> sessionmaker[Session]:
        """An ORM session factory bound to :attr:`engine`."""
        if self._sessions is None:
            self._sessions = sessionmaker(bind=self.engine)
        return self._sessions

    def describe(self) -> str:
        """``URL (purpose database, from SOURCE)``, password masked: the start line."""
        return f"{self.display_url} ({self.purpose}' database, from {self.source})"

    def dispose(self) -> None:
        """Close pooled connections (the engine stays usable and reconnects)."""
        if self._engine is not None:
            self._engine.dispose()

    def check_writable(
        self, *, upgrade_empty: bool = True, min_free_bytes: int | None = None, again: bool = False
    ) -> None:
        """Pre-flight for recording (once unless ``again``): ``BadInput`` on any problem."""
        from soclab.data.preflight import MIN_FREE_BYTES, open_for_recording

        if self.checked_for_writing and not again:
            return
        open_for_recording(
            self,
            upgrade_empty=upgrade_empty,
            min_free_bytes=MIN_FREE_BYTES if min_free_bytes is None else min_free_bytes,
        )
        self.checked_for_writing = self.checked_for_reading = True

    def check_readable(self) -> None:
        """Pre-flight for reading (once): exists, reachable, soclab's schema."""
        from soclab.data.preflight import open_for_reading

        if self.checked_for_reading:
            return
        open_for_reading(self)
        self.checked_for_reading = True

    def __repr__(self) -> str:
        return f"Database({self.display_url!r}, purpose={self.purpose!r})"


def open_database(
    url: str | None = None,
    *,
    purpose: str = PARTICIPANTS,
    write: bool = True,
    create_implicit: bool = True,
    min_free_bytes: int | None = None,
    start: Path | None = None,
    announce: Callable[[Database], None] | None = None,
) -> Database:
    """Locate, parse and check the ``purpose`` database; ``BadInput`` on any problem.

    ``write``: checked for recording (an empty database gets the schema); else for
    reading only (nothing is created). ``create_implicit=False``: refuse to create
    the default file nobody chose (``play``: no second pilot database by accident).
    ``announce`` is called with the database once it passed the checks (a problem
    is one line that names the database itself).
    """
    location = locate(url, purpose=purpose, start=start)
    database = Database.at(location)
    if not database.exists() and database.implicit:
        if write and not create_implicit:
            raise BadInput(
                f"no database chosen: this would create {database.display_url}; run "
                "`soclab db init` in the study's folder (writes soclab.toml), or give "
                f"--db URL or ${_db.ENV_VAR}"
            )
        if not write:
            raise BadInput(
                f"database {database.display_url}: no such file (no {project.FILE_NAME} in "
                f"{Path.cwd()} or above, ${_db.ENV_VAR} unset); run from the study's folder "
                "or give --db URL"
            )
    if write:
        database.check_writable(min_free_bytes=min_free_bytes)
    else:
        database.check_readable()
    if announce is not None:
        announce(database)
    return database


def as_database(
    db: Database | str | None,
    *,
    write: bool = False,
    purpose: str = PARTICIPANTS,
    min_free_bytes: int | None = None,
    create_implicit: bool = True,
) -> Database:
    """``db`` itself (checked for ``write`` or reading), or the database its URL names
    (:func:`open_database`, with ``purpose`` and ``create_implicit``)."""
    if isinstance(db, Database):
        if write:
            db.check_writable(min_free_bytes=min_free_bytes)
        else:
            db.check_readable()
        return db
    return open_database(
        db,
        purpose=purpose,
        write=write,
        min_free_bytes=min_free_bytes,
        create_implicit=create_implicit,
    )


__all__ = [
    "PARTICIPANTS",
    "SIMULATIONS",
    "SIM_ENV_VAR",
    "Database",
    "Location",
    "as_database",
    "beside",
    "locate",
    "open_database",
]
