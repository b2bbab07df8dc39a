"""The one recording API shared by the participant app and the model (docs/design.md §6).

Usage::

    with Recorder(db) as rec:   # the command's Database (data.database.open_database), or a URL
        sid = rec.start_session(participant_code="P001", kind="human", mode="run",
                                master_seed=1, config={...}, level_order=[...], display={...})
        rid = rec.start_run(sid, level_id="a_cone_marked_light", level_hash="…", seed=123, order=0)
        rec.record_frames(rid, tick=1, t=1/60, x=400.0, y=0.0, input=0, drift=0.0)  # or arrays
        rec.record_event(rid, 1, "key_down", payload={"key": "left"})
        rec.record_probe(rid, tick=900, probe="p1", question="…", scale="1-7", rating=5)
        rec.end_run(rid, status="completed", summary={"crashes": 1})
        rec.end_session(sid, status="completed")

Resuming: ``find_resumable(code)`` → :class:`data.lifecycle.ResumeInfo`, then
``resume_session(id)``. Bulk simulations: ``summaries_only=True`` and ``add_runs``.
Participant kinds: ``human``, ``bot`` (the app's scripted player), ``model``.

The ``record_*`` calls (:mod:`data.ticks`) only validate and enqueue; a writer
thread (:mod:`data.writer`) commits at least every ``flush_interval`` seconds and
at each run's and session's end. Those ends and ``record_fit`` are synchronous
(:mod:`data.store`); ``end_run`` stores the run's frame count and checksum,
``end_session`` the session digest (:mod:`data.integrity`).

Errors: construction (and :meth:`Recorder.check`) raise ``BadInput`` for every
database problem a user can cause, before anybody plays. A background write that
fails is retried with the rows kept (lost connection, lock, full disk) for up to
``fail_after`` seconds, and a run's or session's end waits ``end_flush_s`` for it.
Once writing has failed, the next call raises :class:`StorageFault`: everything not
stored is in a rescue file next to the database (:mod:`data.faults`), and its
one-line message says why, where the file is and what could be marked. Misuse by
calling code (ticks going backwards, unknown run ids) raises ``ValueError``.
"""

from __future__ import annotations

import atexit
import contextlib
import socket
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from soclab.common.errors import BadInput
from soclab.data import lifecycle, store
from soclab.data.columns import text
from soclab.data.database import Database, as_database
from soclab.data.db import describe_error
from soclab.data.faults import RecordingError, StorageFault, rescue_on_close
from soclab.data.lifecycle import ResumeInfo
from soclab.data.migrate import ensure_schema
from soclab.data.preflight import MIN_FREE_BYTES, probe_write
from soclab.data.schema import RUN_STATUSES, Participant, Run, Session, utcnow
from soclab.data.store import validate_participant_code
from soclab.data.ticks import RunState, TickRecording
from soclab.data.writer import Writer
from sqlalchemy import Connection, insert, select, update
from sqlalchemy.exc import DBAPIError

__all__ = [
    "Recorder",
    "RecordingError",
    "ResumeInfo",
    "StorageFault",
    "check",
    "validate_participant_code",
]

#: How long ``end_run``/``end_session`` wait for the writer through a transient fault.
END_FLUSH_S = 15.0
#: How long the writer keeps retrying once a storage fault is declared.
FAULT_GRACE_S = 2.0


def check(db: Database | str | None = None) -> str:
    """Check that ``db`` can be recorded into (see :class:`Recorder`); returns it for display."""
    database = as_database(db, write=True)
    database.dispose()
    return database.display_url


@dataclass
class _SessionState:
    participant_code: str
    kind: str
    summaries_only: bool
    level_order: list[str]


class Recorder(TickRecording):
    """Records sessions, runs, frames, model frames, events, probes and fits.

    ``db``: the command's :class:`data.database.Database`, checked for recording once;
    a URL or ``None`` is opened here (the participants' database, located as
    :func:`data.database.locate` says). An empty database is built to the newest schema; an
    older or newer schema, or an unusable database, raises ``BadInput``.
    ``station`` names this testing station (default: the host name).
    ``flush_interval`` bounds how much recorded data a killed process can lose.
    ``heartbeat_interval`` and ``stale_after`` govern dead-session detection,
    which runs once here, on construction, and again in :meth:`find_resumable`.
    """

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
        self.station = (station or socket.gethostname())[:64]
        self.stale_after = stale_after
        self.end_flush_s = end_flush_s
        self._sessions: dict[int, _SessionState] = {}
        self._runs: dict[int, RunState] = {}
        self._lock = threading.RLock()
        self._closed = False
        self._fault: StorageFault | None = None
        self.aborted_on_start = self.mark_dead_sessions()
        self._writer = Writer(
            self.engine,
            flush_interval=flush_interval,
            heartbeat_interval=heartbeat_interval,
            fail_after=fail_after,
        )
        self._writer.start()
        atexit.register(self.close)

    # -- housekeeping --------------------------------------------------------------
    def __enter__(self) -> Recorder:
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
            with self._lock, self.engine.connect() as conn:
                conn.execution_options(sqlite_immediate=True)
                with conn.begin():
                    yield conn
        except DBAPIError as exc:
            raise RecordingError(f"database {self.where}: {describe_error(exc)}") from exc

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
        except (DBAPIError, OSError, TimeoutError) as exc:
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
        if failure is not None:
            raise rescue_on_close(self, failure) from failure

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

        self._fault = rescue_and_mark(self, cause, what, run_end)
        self._sessions.clear()
        for st in self._runs.values():
            st.open = False
        return self._fault

    def _run_end_values(self, st: RunState) -> dict[str, Any]:
        if st.summaries_only:
            return {}
        return {"n_frames": st.n_frames, "frames_checksum": st.digest.hexdigest()}

    # -- sessions ----------------------------------------------------------------
    def start_session(
        self,
        participant_code: str,
        kind: str,
        mode: str,
        master_seed: int,
        config: Mapping[str, Any] | None = None,
        counterbalancing_cell: int | None = None,
        level_order: Sequence[str] = (),
        display: Mapping[str, Any] | None = None,
        model_params: Mapping[str, Any] | None = None,
        summaries_only: bool = False,
    ) -> int:
        """Open a session (status *running*) with its provenance; returns its id.

        ``kind``: ``human``, ``bot`` or ``model``. ``display`` (people): ``width``,
        ``height`` in px and the measured ``refresh_hz``; other keys are kept in
        ``session.display``. ``model_params`` (models): the model's parameters.
        ``summaries_only``: the session stores run summaries, no frames (models only).
        """
        self._raise_writer_error()
        code = validate_participant_code(participant_code)
        row = store.session_row(
            kind=kind,
            mode=mode,
            master_seed=master_seed,
            config=config,
            counterbalancing_cell=counterbalancing_cell,
            level_order=level_order,
            display=display,
            model_params=model_params,
            summaries_only=summaries_only,
            station=self.station,
        )
        with self._tx() as conn:
            pid = store.participant_id(conn, code, kind)
            if kind == "human":
                store.refuse_parallel_session(conn, pid, code)
            sid = conn.execute(
                insert(Session).values(participant_id=pid, **row).returning(Session.id)
            ).scalar_one()
        self._sessions[sid] = _SessionState(code, kind, bool(summaries_only), row["level_order"])
        self._writer.watch_session(sid)
        return sid

    def end_session(self, session_id: int, status: str = "completed") -> None:
        """Flush and close a session (*completed* or *aborted*); its open runs are aborted."""
        if status not in ("completed", "aborted"):
            raise ValueError(f"session status must be completed or aborted, not {status!r}")
        self._known_session(session_id)
        try:
            self.flush(self.end_flush_s)
            self._finish_session(session_id, status)
        except StorageFault:
            raise
        except RecordingError as exc:
            raise self._storage_fault(exc, f"session {session_id}", None) from exc

    def _finish_session(self, session_id: int, status: str, reason: str | None = None) -> None:
        ends = {
            rid: self._run_end_values(st)
            for rid, st in self._runs.items()
            if st.session_id == session_id and st.open
        }
        with self._tx() as conn:
            store.finish_session(conn, session_id, status, reason=reason, run_ends=ends)
        self._writer.unwatch_session(session_id)
        self._sessions.pop(session_id, None)
        for st in self._runs.values():
            if st.session_id == session_id:
                st.open = False

    def _known_session(self, session_id: int) -> _SessionState:
        state = self._sessions.get(session_id)
        if state is None:
            self._raise_writer_error()
            raise ValueError(
                f"session {session_id} is not open in this recorder (start or resume it first)"
            )
        return state

    # -- resume ------------------------------------------------------------------
    def find_resumable(self, participant_code: str) -> ResumeInfo | None:
        """The participant's interrupted session, if its last session stopped mid-way."""
        code = validate_participant_code(participant_code)
        self.mark_dead_sessions()
        with self.engine.connect() as conn:
            return lifecycle.find_resumable(conn, code)

    def resume_session(self, session_id: int) -> ResumeInfo:
        """Continue recording into an aborted participant session; returns where to go on."""
        self._raise_writer_error()
        with self._tx() as conn:
            row = conn.execute(
                select(Session.status, Session.summaries_only, Participant.code, Participant.kind)
                .join(Participant, Participant.id == Session.participant_id)
                .where(Session.id == session_id)
            ).first()
            if row is None:
                raise BadInput(f"session {session_id} does not exist in {self.where}")
            info = lifecycle.find_resumable(conn, row.code)
            if info is None or info.session_id != session_id:
                raise BadInput(
                    f"session {session_id} of {row.code!r} cannot be resumed "
                    f"(status {row.status}; only the latest aborted session with levels left can)"
                )
            if not lifecycle.reopen_session(conn, session_id, station=self.station):
                raise BadInput(f"session {session_id} was resumed elsewhere meanwhile")
        self._sessions[session_id] = _SessionState(
            row.code, row.kind, bool(row.summaries_only), list(info.level_order)
        )
        self._writer.watch_session(session_id)
        return info

    # -- runs --------------------------------------------------------------------
    def start_run(
        self, session_id: int, level_id: str, level_hash: str, seed: int, order: int
    ) -> int:
        """Open a run (one attempt at one level); returns its id.

        Starting an ``order`` that was attempted before makes a new attempt, which
        must keep the level and the seed of the first one (resume keeps seeds).
        """
        self._raise_writer_error()
        sess = self._known_session(session_id)
        level_id = text(level_id, "level id", 64)
        level_hash = text(level_hash, "level hash", 64)
        seed = store.seed_value(seed, "run seed")
        order = int(order)
        if order < 0:
            raise BadInput(f"run order {order} is negative")
        if sess.level_order and order < len(sess.level_order):
            if sess.level_order[order] != level_id:
                raise BadInput(
                    f"run order {order} of session {session_id} is level "
                    f"{sess.level_order[order]!r} in the session's level order, not {level_id!r}"
                )
        with self._tx() as conn:
            rid = store.insert_run(conn, session_id, level_id, level_hash, seed, order)
        self._runs[rid] = RunState(session_id, sess.summaries_only)
        return rid

    def end_run(
        self, run_id: int, status: str = "completed", summary: Mapping[str, Any] | None = None
    ) -> None:
        """Flush the run's rows, then store its status, end time, summary, count and checksum.

        ``summary`` is free JSON (crashes, strategy changes, dropped frames…);
        ``n_frames`` and ``n_model_frames`` (rows recorded) are added unless given.
        If the database cannot be written, raises :class:`StorageFault` (see module).
        """
        if status not in RUN_STATUSES or status == "running":
            raise ValueError(f"run status must be completed or aborted, not {status!r}")
        st = self._run(run_id)
        summ = dict(summary or {})
        if not st.summaries_only:
            summ.setdefault("n_frames", st.n_frames)
            summ.setdefault("n_model_frames", st.n_model_frames)
        values = {"status": status, "ended_at": utcnow(), "summary": summ}
        values |= self._run_end_values(st)
        try:
            self.flush(self.end_flush_s)
            with self._tx() as conn:
                conn.execute(update(Run).where(Run.id == run_id).values(**values))
        except StorageFault:
            raise
        except RecordingError as exc:
            raise self._storage_fault(exc, f"run {run_id}", {"run_id": run_id, **values}) from exc
        st.open = False

    def add_runs(
        self, session_id: int, runs: Iterable[Mapping[str, Any]], status: str = "completed"
    ) -> list[int]:
        """Store finished runs in one transaction (bulk simulations); returns their ids.

        Each mapping holds ``level_id``, ``level_hash``, ``seed``, ``order`` and
        optionally ``summary``, ``attempt``, ``started_at``, ``ended_at``.
        """
        self._raise_writer_error()
        self._known_session(session_id)
        with self._tx() as conn:
            return store.insert_runs(conn, session_id, runs, status)

    def _run(self, run_id: int) -> RunState:
        st = self._runs.get(run_id)
        if st is None:
            raise ValueError(f"run {run_id} was not started by this recorder")
        return st

    # -- fits ----------------------------------------------------------------------
    def record_fit(
        self,
        participant_code: str,
        model_variant: str,
        method: str,
        params: Mapping[str, Any],
        **more: Any,
    ) -> int:
        """Store a per-participant fit (docs/design.md §7) for an existing participant.

        ``more``: ``uncertainty``, ``objective``, ``loglik``, ``aic``, ``bic``,
        ``n_simulations``, ``run_ids``, ``config`` (:func:`data.store.insert_fit`).
        """
        with self._tx() as conn:
            return store.insert_fit(
                conn, self.where, participant_code, model_variant, method, params, **more
            )
