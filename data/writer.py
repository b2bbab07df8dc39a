"""The background writer: batches rows off the caller's loop and writes them in bulk.

The 60 Hz participant loop must not wait for the disk. :class:`Writer` is a
daemon thread that takes rows from a queue, buffers them per table and writes them
in one transaction

* every ``flush_interval`` seconds (default 0.5 s), so a killed process loses at
  most that much plus one write; the caller only appends to a deque and the
  writer is not woken per tick, which keeps thread switches off the 60 Hz loop;
* as soon as ``max_rows`` rows are waiting (bulk simulations);
* whenever a caller asks for it through :meth:`Writer.barrier` (each run's end,
  ``flush()``, ``close()``).

Frames and model frames use the fastest path each backend offers: ``executemany``
of plain tuples on SQLite, ``COPY … FROM STDIN`` on PostgreSQL. Every
``heartbeat_interval`` seconds the thread also stamps ``session.heartbeat_at`` of
the sessions it was told are open, which is how a later start tells a dead
session from a live one.

Transient database errors (a lock, a dropped connection, a full disk) keep the
buffered rows and are retried; once they persist for ``fail_after`` seconds, or
on a non-transient error, the writer stores the exception in :attr:`Writer.error`
and the :class:`~data.recorder.Recorder` raises it on the caller's next call.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from soclab.data.columns import FRAME_COLUMNS, MODEL_FRAME_COLUMNS, rows
from soclab.data.schema import Event, ProbeResponse, Session, utcnow
from sqlalchemy import Connection, Engine, update
from sqlalchemy.exc import DBAPIError, OperationalError

#: Pause between attempts to write after a transient error.
RETRY_S = 0.25
#: How long ``close()`` keeps retrying through a transient error before giving up.
STOP_GRACE_S = 30.0


@dataclass
class Barrier:
    """A flush request; the caller waits on ``done`` and then looks at ``error``."""

    done: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None
    #: For a stop: how long to keep retrying through a transient error before giving up.
    grace: float = 30.0


@dataclass
class _Buffers:
    frames: list[tuple[Any, ...]] = field(default_factory=list)
    model_frames: list[tuple[Any, ...]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    probes: list[dict[str, Any]] = field(default_factory=list)

    def count(self) -> int:
        return len(self.frames) + len(self.model_frames) + len(self.events) + len(self.probes)


class Writer(threading.Thread):
    """Daemon thread owning all bulk writes of one :class:`~data.recorder.Recorder`."""

    def __init__(
        self,
        engine: Engine,
        *,
        flush_interval: float = 0.5,
        heartbeat_interval: float = 2.0,
        max_rows: int = 100_000,
        fail_after: float = 120.0,
        check: Callable[[], None] | None = None,
    ) -> None:
        super().__init__(name="soclab-db-writer", daemon=True)
        self.engine = engine
        #: Raises when the database is no longer the one opened (data.place.Place.check);
        #: called before every write, so nothing goes into a file nobody can reach.
        self.check = check
        #: The check failed: nothing is written any more (the rows stay for a rescue file).
        self.check_failed = False
        self.flush_interval = flush_interval
        self.heartbeat_interval = heartbeat_interval
        self.max_rows = max_rows
        self.fail_after = fail_after
        self.error: BaseException | None = None
        self.last_error: BaseException | None = None
        self.rows_written = 0
        self._items: deque[tuple[Any, ...]] = deque()
        self._wake = threading.Event()
        self._buf = _Buffers()
        self._failing_since: float | None = None
        self._retry_at = 0.0
        self._sessions: set[int] = set()
        self._sessions_lock = threading.Lock()

    # -- called from the recording thread ------------------------------------------
    def put(self, item: tuple[Any, ...]) -> None:
        """Queue one item (a deque append: the writer is not woken per tick).

        ``("f", row)`` / ``("m", row)``: one frame / model-frame tuple in column order;
        ``("F", (run_id, columns))`` / ``("M", (run_id, columns))``: numpy columns of
        many ticks (without run_id), turned into rows here, off the caller's thread;
        ``("e", dict)`` an event row; ``("p", dict)`` a probe-response row.
        """
        self._items.append(item)
        if item[0] in ("F", "M") and len(item[1][1][0]) >= self.max_rows // 10:
            self._wake.set()  # bulk data: start writing now

    def barrier(
        self, timeout: float = 30.0, *, stop: bool = False, grace: float | None = None
    ) -> None:
        """Block until everything queued before this call is committed (or raise).

        ``stop``: the thread ends afterwards, giving up on a transient error after
        ``grace`` seconds (default ``STOP_GRACE_S``); the rows it could not write stay
        in :attr:`buffers` for a rescue file.
        """
        b = Barrier(grace=STOP_GRACE_S if grace is None else grace)
        self._items.append(("stop" if stop else "barrier", b))
        self._wake.set()
        if not b.done.wait(timeout):
            raise TimeoutError(f"database writer did not flush within {timeout:.0f} s")
        if b.error is not None:
            raise b.error

    def pending_rows(self) -> int:
        """Rows held but not yet committed (only meaningful once the thread stopped)."""
        return self._buf.count() + sum(1 for i in self._items if i[0] not in ("barrier", "stop"))

    @property
    def buffers(self) -> _Buffers:
        """The rows not yet committed, draining what is still queued (thread stopped)."""
        while self._items:
            item = self._items.popleft()
            if item[0] not in ("barrier", "stop"):
                self._accept(item)
        return self._buf

    def stop(self, timeout: float, grace: float) -> None:
        """Flush what can be flushed within ``grace`` s, end the thread; raise its error."""
        try:
            self.barrier(timeout, stop=True, grace=grace)
        finally:
            self.join(timeout=5.0)

    def watch_session(self, session_id: int) -> None:
        """Keep stamping this session's heartbeat."""
        with self._sessions_lock:
            self._sessions.add(session_id)

    def unwatch_session(self, session_id: int) -> None:
        with self._sessions_lock:
            self._sessions.discard(session_id)

    # -- the thread ----------------------------------------------------------------
    def run(self) -> None:
        """The thread's body: the write loop; if it ever breaks, fail loudly, not silently."""
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - recorded, then reported to every caller
            self.error = self.error or exc
            self._answer_until_stopped()

    def _answer_until_stopped(self) -> None:
        """After a crash: answer every barrier with the error until told to stop.

        Data rows stay queued, so that ``close()`` can still rescue them.
        """
        while True:
            self._wake.wait(RETRY_S)
            self._wake.clear()
            kept: list[tuple[Any, ...]] = []
            stopped = False
            while self._items:
                item = self._items.popleft()
                if item[0] in ("barrier", "stop"):
                    item[1].error = self.error
                    item[1].done.set()
                    stopped = stopped or item[0] == "stop"
                else:
                    kept.append(item)
            self._items.extendleft(reversed(kept))
            if stopped:
                return

    def _loop(self) -> None:
        """Wake every ``flush_interval`` (or when asked), drain the queue, write, beat.

        A barrier is answered once its rows are committed, or with the error when
        writing has failed for good; through a transient failure it waits while
        the rows are retried (a stop gives up after ``STOP_GRACE_S``).
        """
        next_beat = time.monotonic() + self.heartbeat_interval
        waiters: list[Barrier] = []
        stop: Barrier | None = None
        stop_since = 0.0
        while True:
            wait = min(self.flush_interval, max(0.0, next_beat - time.monotonic()))
            if waiters or stop is not None:
                wait = min(wait, RETRY_S)
            self._wake.wait(wait)
            self._wake.clear()
            while True:
                try:
                    item = self._items.popleft()
                except IndexError:
                    break
                kind = item[0]
                if kind == "barrier":
                    waiters.append(item[1])
                elif kind == "stop":
                    stop, stop_since = item[1], time.monotonic()
                else:
                    self._accept(item)
                    if self._buf.count() >= self.max_rows:
                        self._flush()
            forced = bool(waiters) or stop is not None
            err = self._flush(force=forced) if (forced or self._buf.count()) else None
            done = err is None or self.error is not None
            if stop is not None and time.monotonic() - stop_since > stop.grace:
                done = True
            if done:
                for w in [*waiters, *([stop] if stop else [])]:
                    w.error = err
                    w.done.set()
                waiters = []
                if stop is not None:
                    return
            if time.monotonic() >= next_beat:
                self._heartbeat()
                next_beat = time.monotonic() + self.heartbeat_interval

    def _accept(self, item: tuple[Any, ...]) -> None:
        kind, payload = item
        if kind == "f":
            self._buf.frames.append(payload)
        elif kind == "F":
            self._buf.frames.extend(rows(*payload))
        elif kind == "m":
            self._buf.model_frames.append(payload)
        elif kind == "M":
            self._buf.model_frames.extend(rows(*payload))
        elif kind == "e":
            self._buf.events.append(payload)
        elif kind == "p":
            self._buf.probes.append(payload)
        else:  # pragma: no cover - a programming error inside the data layer
            raise ValueError(f"unknown writer item {kind!r}")

    def _flush(self, *, force: bool = False) -> BaseException | None:
        """Write all buffered rows in one transaction; returns the error, if any.

        A transient error keeps the rows for a retry (no sooner than ``RETRY_S``
        unless forced); it becomes :attr:`error` once it has lasted ``fail_after``.
        """
        if self.check_failed:
            return self.error
        if self._buf.count() == 0 and not force:
            return self.error
        if not force and time.monotonic() < self._retry_at:
            return None
        if self.check is not None and self.error is None:
            try:
                self.check()
            except Exception as exc:  # noqa: BLE001 - the database is gone: never transient
                self.error = self.last_error = exc
                self.check_failed = True
                return exc
        if self._buf.count() == 0:
            return self.error
        try:
            with self.engine.connect() as conn:
                conn.execution_options(sqlite_immediate=True)
                with conn.begin():
                    self._write(conn, self._buf)
        except Exception as exc:  # noqa: BLE001 - classified below
            now = time.monotonic()
            self.last_error = exc
            if not _transient(exc):
                self.error = exc
                return exc
            self._failing_since = self._failing_since or now
            self._retry_at = now + RETRY_S
            if now - self._failing_since >= self.fail_after:
                self.error = exc
            return exc
        self.rows_written += self._buf.count()
        self._buf = _Buffers()
        self._failing_since = None
        return None

    def _write(self, conn: Connection, buf: _Buffers) -> None:
        if buf.frames:
            self._bulk(conn, "frame", FRAME_COLUMNS, buf.frames)
        if buf.model_frames:
            self._bulk(conn, "model_frame", MODEL_FRAME_COLUMNS, buf.model_frames)
        if buf.events:
            conn.execute(Event.__table__.insert(), buf.events)
        if buf.probes:
            conn.execute(ProbeResponse.__table__.insert(), buf.probes)

    def _bulk(
        self, conn: Connection, table: str, columns: Sequence[str], rows: list[tuple[Any, ...]]
    ) -> None:
        bulk_insert(conn, table, columns, rows)

    def _heartbeat(self) -> None:
        with self._sessions_lock:
            ids = sorted(self._sessions)
        if not ids or self.error is not None:
            return
        if self.check_failed:
            return
        if self.check is not None:
            try:
                self.check()
            except Exception as exc:  # noqa: BLE001 - the database is gone: never transient
                self.error = self.error or exc
                self.check_failed = True
                return
        try:
            with self.engine.connect() as conn:
                conn.execution_options(sqlite_immediate=True)
                with conn.begin():
                    conn.execute(
                        update(Session)
                        .where(Session.id.in_(ids), Session.status == "running")
                        .values(heartbeat_at=utcnow())
                    )
        except Exception as exc:  # noqa: BLE001 - a missed heartbeat is retried next time
            if not _transient(exc):
                self.error = exc


def bulk_insert(
    conn: Connection, table: str, columns: Sequence[str], rows: Iterable[tuple[Any, ...]]
) -> None:
    """Insert plain tuples fast: COPY on PostgreSQL, executemany on SQLite."""
    cols = ", ".join(f'"{c}"' for c in columns)
    if conn.dialect.name == "postgresql":
        raw = conn.connection.dbapi_connection
        assert raw is not None
        with raw.cursor() as cur:
            with cur.copy(f'COPY "{table}" ({cols}) FROM STDIN') as copy:
                for row in rows:
                    copy.write_row(row)
        return
    marks = ", ".join("?" * len(columns))
    conn.exec_driver_sql(f'INSERT INTO "{table}" ({cols}) VALUES ({marks})', list(rows))


#: SQLSTATE classes worth retrying: connection lost (08), out of resources such as a
#: full disk (53), server shutting down or restarting (57), serialisation/deadlock (40).
_TRANSIENT_SQLSTATE = ("08", "40", "53", "57")
_TRANSIENT_SQLITE = ("locked", "busy", "disk is full", "disk i/o error")


def _transient(exc: BaseException) -> bool:
    """Errors worth retrying with the rows kept: locks, lost connections, a full disk."""
    if not isinstance(exc, DBAPIError):
        return isinstance(exc, OSError)
    if exc.connection_invalidated:
        return True
    sqlstate = getattr(exc.orig, "sqlstate", None)
    if sqlstate:
        return str(sqlstate)[:2] in _TRANSIENT_SQLSTATE
    if isinstance(exc, OperationalError):
        text = str(exc.orig).lower()
        return any(word in text for word in _TRANSIENT_SQLITE) or "connection" in text
    return False
