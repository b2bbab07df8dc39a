"""The database is where we think it is: the SQLite file a recorder opened stays that file.

SQLite writes through the file descriptors it opened. If the file is deleted or
replaced while a session runs (an experimenter tidying up, a sync tool, a backup
restored over it), every write still succeeds, into an inode nobody can reach any
more, and the session would end "recorded" with its data gone. So a
:class:`Place` notes the file's device and inode when the recorder opens it, and
:meth:`Place.check` (called by the writer before every flush and at each run's and
session's end) raises :class:`DatabaseGone` once the path no longer leads to that
file. The recorder then treats it as a storage fault (:mod:`data.faults`).

The place also keeps one *anchor* connection open on the file from the start.
Through it, the rows already committed to the vanished file can still be read:
:meth:`Place.snapshot` copies whole sessions (participant, session, runs, frames,
model frames, events, probe answers) into a rescue file, so ``soclab db rescue``
can put every tick into a new database. PostgreSQL needs none of this: a dropped
database is an error the driver reports.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from soclab.data.columns import FRAME_COLUMNS, MODEL_FRAME_COLUMNS
from soclab.data.db import is_sqlite, sqlite_path
from soclab.data.schema import Event, Frame, ModelFrame, Participant, ProbeResponse, Run, Session
from sqlalchemy import Connection, Select, create_engine, select
from sqlalchemy.engine import URL
from sqlalchemy.pool import StaticPool


class DatabaseGone(RuntimeError):
    """The database file was deleted or replaced while it was being recorded into."""


class Place:
    """Where a recorder's database lives; for SQLite, the file's identity and an anchor."""

    def __init__(self, url: URL) -> None:
        self.url = url
        self.path: Path | None = sqlite_path(url) if is_sqlite(url) else None
        self._identity: tuple[int, int] | None = None
        self._anchor: sqlite3.Connection | None = None
        self._lock = threading.Lock()
        #: Sessions recorded through this place; read back at once when the file vanishes.
        self.sessions: set[int] = set()
        self._early: dict[str, Any] | None = None
        if self.path is not None:
            anchor = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            anchor.execute("SELECT count(*) FROM session").fetchone()  # opens the WAL too
            st = os.stat(self.path)
            self._identity = (st.st_dev, st.st_ino)
            self._anchor = anchor

    def check(self) -> None:
        """Raise :class:`DatabaseGone` if the path no longer leads to the file opened."""
        if self.path is None or self._identity is None:
            return
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            self._read_early()
            raise DatabaseGone(f"the database file {self.path} was deleted") from None
        except OSError as exc:
            raise DatabaseGone(f"the database file {self.path} cannot be reached: {exc}") from None
        if (st.st_dev, st.st_ino) != self._identity:
            self._read_early()
            raise DatabaseGone(f"the database file {self.path} was replaced by another file")

    def _read_early(self) -> None:
        """Read the sessions back as soon as the file is found gone, before anything else
        (another process checkpointing a WAL left at the path) can take rows away."""
        if self._early is None and self.sessions:
            try:
                self._early = self._read(sorted(self.sessions))
            except Exception:  # noqa: BLE001 - snapshot() tries again and reports it
                self._early = None

    @property
    def can_snapshot(self) -> bool:
        return self._anchor is not None

    def snapshot(self, session_ids: Sequence[int]) -> dict[str, Any]:
        """Every committed row of these sessions, read through the anchor connection.

        Rows are typed as the ORM types them (JSON decoded, times as datetimes);
        frames and model frames as column lists and row tuples.
        """
        if self._anchor is None or not session_ids:
            return {}
        early = self._early
        if early is not None and set(session_ids) <= {s["id"] for s in early["session"]}:
            return early
        return self._read(session_ids)

    def _read(self, session_ids: Sequence[int]) -> dict[str, Any]:
        assert self._anchor is not None
        anchor = self._anchor
        engine = create_engine("sqlite://", creator=lambda: anchor, poolclass=StaticPool)
        ids = list(session_ids)
        with self._lock, engine.connect() as conn:
            sessions = _rows(conn, select(Session.__table__).where(Session.id.in_(ids)))
            pids = sorted({s["participant_id"] for s in sessions})
            runs = _rows(conn, select(Run.__table__).where(Run.session_id.in_(ids)))
            rids = [r["id"] for r in runs]
            out: dict[str, Any] = {
                "participant": _rows(
                    conn, select(Participant.__table__).where(Participant.id.in_(pids))
                ),
                "session": sessions,
                "run": runs,
                "event": _rows(conn, select(Event.__table__).where(Event.session_id.in_(ids))),
                "probe_response": _rows(
                    conn, select(ProbeResponse.__table__).where(ProbeResponse.run_id.in_(rids))
                ),
            }
            for name, model, columns in (
                ("frame", Frame, FRAME_COLUMNS),
                ("model_frame", ModelFrame, MODEL_FRAME_COLUMNS),
            ):
                cols = [getattr(model, c) for c in columns]
                query = (
                    select(*cols).where(model.run_id.in_(rids)).order_by(model.run_id, model.tick)
                )
                out[name] = {
                    "columns": list(columns),
                    "rows": [tuple(r) for r in conn.execute(query)],
                }
        return out

    def close(self) -> None:
        if self._anchor is not None:
            with contextlib.suppress(sqlite3.Error):
                self._anchor.close()
            self._anchor = None


def _rows(conn: Connection, query: Select) -> list[dict[str, Any]]:
    return [dict(r._mapping) for r in conn.execute(query)]
