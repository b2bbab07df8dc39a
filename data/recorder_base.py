"""The recorder's plumbing: the database it opened, its writer, flushes, close, faults.

:class:`RecorderBase` takes the command's database (:class:`data.database.Database`, checked for recording),
notes where it is (:mod:`data.place`), starts the writer thread (:mod:`data.writer`),
and owns what every recording call relies on: write transactions, flushing, closing
(open sessions are marked aborted), dead-session detection and the turn from a
failing write into a :class:`~data.faults.StorageFault` with a rescue file
(:mod:`data.faults`). :class:`data.recorder.Recorder` adds the sessions, runs and
fits on top; its module docstring describes the API as a whole.
"""

from __future__ import annotations

import atexit
import contextlib
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from soclab.common import signals
from soclab.common.errors import BadInput
from soclab.data import lifecycle, store
from soclab.data.database import Database, as_database
from soclab.data.db import describe_error
from soclab.data.faults import RecordingError, StorageFault, rescue_on_close
from soclab.data.migrate import ensure_schema
from soclab.data.place import DatabaseGone, Place
from soclab.data.preflight import MIN_FREE_BYTES, probe_write
from soclab.data.schema import utcnow
from soclab.data.ticks import RunState, TickRecording
from soclab.data.writer import Writer
from sqlalchemy import Connection
from sqlalchemy.exc import DBAPIError

#: How long ``end_run``/``end_session`` wait for the writer through a transient fault.
END_FLUSH_S = 15.0


def check(db: Database | str | None = None) -> str:
    """Check that ``db`` can be recorded into (see :class:`Recorder`); returns it for display."""
    database = as_database(db, write=True)
    database.dispose()
    return database.display_url


@dataclass
class SessionState:
    participant_code: str
    kind: str
    summaries_only: bool
    level_order: list[str]


class RecorderBase(TickRecording):
    """Database, writer, flush, close and storage faults of a :class:`~data.recorder.Recorder`."""

    def __init__(
        self,
        db: Database | str | None = None,
        *,
        station: str | None = None,
        flush_interval: float = 0.5,
        heartbeat_interval: float = 2.0,
        stale_after: float = 10.0,
        min_free_bytes: int = MIN_FREE_BYTES,
        fail_after: float = 120.0,
        end_flush_s: float = END_FLUSH_S,
    ) -> None:
        if flush_interval <= 0 or flush_interval > 1.0:
            raise ValueError(
                "flush_interval must be in (0, 1] s: at most 1 s of data may be at risk"
            )
        self.db = as_database(db, write=True, min_free_bytes=min_free_bytes)
        self.url, self.engine = self.db.url, self.db.engine
        self.where = self.db.display_url
        try:
            self.place = Place(self.url)  # checked before every write (data/place.py)
        except Exception as exc:  # noqa: BLE001 - the file went away while it was opened
            self.engine.dispose()
            raise BadInput(f"database {self.where}: {describe_error(exc)}") from None
        self.station = (station or socket.gethostname())[:64]
        self.stale_after = stale_after
        self.end_flush_s = end_flush_s
        self._sessions: dict[int, SessionState] = {}
        self._runs: dict[int, RunState] = {}
        #: Who each run is (data.rescue.run_identity), for a rescue file that cannot mix.
        self._identities: dict[int, dict[str, Any]] = {}
        self._uuids: dict[int, str] = {}
        self._lock = threading.RLock()
        self._closed = False
        self._fault: StorageFault | None = None
        self.aborted_on_start = self.mark_dead_sessions()
        self._writer = Writer(
            self.engine,
            flush_interval=flush_interval,
            heartbeat_interval=heartbeat_interval,
            fail_after=fail_after,
            check=self.place.check,
        )
        self._writer.start()
        atexit.register(self.close)

    # -- housekeeping --------------------------------------------------------------
    def __enter__(self) -> RecorderBase:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        try:
            self.close(abort_open=True)
        except RecordingError:
            if exc_type is None:  # do not mask the exception that ended the block
                raise

    def _raise_writer_error(self) -> None:
        """Raise if writing has failed for good; the first time, rescue and mark first."""
        if self._fault is not None:
            raise self._fault
        err = self._writer.error
        if err is not None:
            cause = RecordingError(
                f"database {self.where}: recording failed: {describe_error(err)}"
            )
            cause.__cause__ = err
            if self._closed:
                raise cause
            raise self._storage_fault(cause, "the recorded data", None) from err

    @contextlib.contextmanager
    def _tx(self) -> Iterator[Connection]:
        """One write transaction (immediate on SQLite); driver errors → :class:`RecordingError`."""
        try:
            with signals.deferred(), self._lock, self.engine.connect() as conn:
                conn.execution_options(sqlite_immediate=True)
                with conn.begin():
                    yield conn
                    self.place.check()  # commit only into the file this recorder opened
        except DBAPIError as exc:
            raise RecordingError(f"database {self.where}: {describe_error(exc)}") from exc
        except DatabaseGone as exc:
            raise RecordingError(f"database {self.where}: {exc}") from exc

    @contextlib.contextmanager
    def _or_fault(self, what: str) -> Iterator[None]:
        """A write that fails for good is a storage fault: rescue and mark (data/faults.py)."""
        try:
            yield
        except StorageFault:
            raise
        except RecordingError as exc:
            raise self._storage_fault(exc, what, None) from exc

    def check(self) -> None:
        """Re-check schema version and writability now (``BadInput`` on a problem)."""
        ensure_schema(self.engine, upgrade_empty=False)
        probe_write(self.engine)
        self._raise_writer_error()

    def flush(self, timeout: float = 30.0) -> None:
        """Block until everything recorded so far is committed."""
        if self._closed:
            return
        self._raise_writer_error()
        try:
            self._writer.barrier(timeout)
        except (DBAPIError, OSError, TimeoutError, DatabaseGone) as exc:
            raise RecordingError(
                f"database {self.where}: recording failed: {describe_error(exc)}"
            ) from exc

    @property
    def rows_written(self) -> int:
        """Frames, model frames, events and probes committed by the writer so far."""
        return self._writer.rows_written

    def close(self, abort_open: bool = True) -> None:
        """Flush, stop the writer, and mark sessions this recorder left open as aborted.

        Raises :class:`RecordingError` (after cleaning up, with the unwritten rows
        in a rescue file) if buffered rows could not be written.
        """
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        if self._fault is not None:  # rescued and marked already
            self.engine.dispose()
            self.place.close()
            return
        failure: BaseException | None = None
        try:
            self._writer.barrier(60.0, stop=True)
        except Exception as exc:  # noqa: BLE001 - reported below, after cleanup
            failure = exc
        self._writer.join(timeout=5.0)
        if abort_open:
            for sid in list(self._sessions):
                try:
                    self._finish_session(sid, "aborted", reason="closed without end_session")
                except Exception as exc:  # noqa: BLE001 - the database may be gone
                    failure = failure or exc
        self.engine.dispose()
        try:
            if failure is not None:
                raise rescue_on_close(
                    self._writer, self.place, self.url, failure, self._identities, self._uuids
                ) from failure
        finally:
            self.place.close()

    def mark_dead_sessions(self) -> list[int]:
        """Mark sessions whose process died as aborted (see :mod:`data.lifecycle`)."""
        with self._tx() as conn:
            return lifecycle.mark_dead_sessions(
                conn, station=self.station, stale_after=self.stale_after
            )

    # -- storage faults --------------------------------------------------------------
    def _storage_fault(self, cause: BaseException, what: str, run_end: dict | None) -> StorageFault:
        """Stop writing, save everything not stored to a rescue file, mark what still works."""
        from soclab.data.faults import rescue_and_mark

        now = utcnow()
        runs = [dict(run_end)] if run_end else []
        for rid, st in self._runs.items():
            if st.open and not (run_end and run_end["run_id"] == rid):
                runs.append(
                    {
                        "run_id": rid,
                        "status": "aborted",
                        "ended_at": now,
                        **self._run_end_values(st),
                    }
                )
        self._fault = rescue_and_mark(
            self._writer,
            self.engine,
            self.place,
            cause,
            what,
            sessions=list(self._sessions),
            runs=runs,
            identities=self._identities,
            session_uuids=self._uuids,
        )
        self._sessions.clear()
        for st in self._runs.values():
            st.open = False
        return self._fault

    def _run_end_values(self, st: RunState) -> dict[str, Any]:
        if st.summaries_only:
            return {}
        return {"n_frames": st.n_frames, "frames_checksum": st.digest.hexdigest()}

    def _finish_session(self, session_id: int, status: str, reason: str | None = None) -> None:
        ends = {
            rid: self._run_end_values(st)
            for rid, st in self._runs.items()
            if st.session_id == session_id and st.open
        }
        with signals.deferred():  # a signal waits until the end is stored and known here
            with self._tx() as conn:
                store.finish_session(conn, session_id, status, reason=reason, run_ends=ends)
            self._writer.unwatch_session(session_id)
            self._sessions.pop(session_id, None)
            for st in self._runs.values():
                if st.session_id == session_id:
                    st.open = False

    def _known_session(self, session_id: int) -> SessionState:
        state = self._sessions.get(session_id)
        if state is None:
            self._raise_writer_error()
            raise ValueError(
                f"session {session_id} is not open in this recorder (start or resume it first)"
            )
        return state
