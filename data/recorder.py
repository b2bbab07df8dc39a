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

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from soclab.common import signals
from soclab.common.errors import BadInput
from soclab.data import lifecycle, store
from soclab.data.columns import text
from soclab.data.faults import RecordingError, StorageFault
from soclab.data.lifecycle import ResumeInfo
from soclab.data.recorder_base import RecorderBase, SessionState
from soclab.data.rescue_file import run_identity
from soclab.data.schema import RUN_STATUSES, Participant, Run, Session, utcnow
from soclab.data.store import validate_participant_code
from soclab.data.ticks import RunState
from sqlalchemy import insert, select, update

__all__ = ["Recorder"]


class Recorder(RecorderBase):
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
        with self._or_fault("a new session"), self._tx() as conn:
            pid = store.participant_id(conn, code, kind)
            if kind == "human":
                store.refuse_parallel_session(conn, pid, code)
            sid, uuid = conn.execute(
                insert(Session)
                .values(participant_id=pid, **row)
                .returning(Session.id, Session.uuid)
            ).one()
        self._uuids[sid] = uuid
        self.place.sessions.add(sid)
        self._sessions[sid] = SessionState(code, kind, bool(summaries_only), row["level_order"])
        self._writer.watch_session(sid)
        return sid

    def end_session(self, session_id: int, status: str = "completed") -> None:
        """Flush and close a session (*completed* or *aborted*); its open runs are aborted."""
        if status not in ("completed", "aborted"):
            raise ValueError(f"session status must be completed or aborted, not {status!r}")
        if status == "aborted" and session_id in self._uuids and session_id not in self._sessions:
            return  # it ended already (a signal came just after): that end stands
        self._known_session(session_id)
        try:
            self.flush(self.end_flush_s)
            self._finish_session(session_id, status)
        except StorageFault:
            raise
        except RecordingError as exc:
            raise self._storage_fault(exc, f"session {session_id}", None) from exc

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
        with self._or_fault(f"the resume of session {session_id}"), self._tx() as conn:
            row = conn.execute(
                select(
                    Session.status,
                    Session.uuid,
                    Session.summaries_only,
                    Participant.code,
                    Participant.kind,
                )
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
        self._sessions[session_id] = SessionState(
            row.code, row.kind, bool(row.summaries_only), list(info.level_order)
        )
        self._uuids[session_id] = row.uuid
        self.place.sessions.add(session_id)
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
        with self._or_fault(f"a new run of session {session_id}"), self._tx() as conn:
            rid = store.insert_run(conn, session_id, level_id, level_hash, seed, order)
            attempt = conn.execute(select(Run.attempt).where(Run.id == rid)).scalar_one()
        self._runs[rid] = RunState(session_id, sess.summaries_only)
        self._identities[rid] = run_identity(
            rid, session_id, self._uuids[session_id], order, attempt, level_hash, seed
        )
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
        if not st.open:
            if status == "aborted":
                return  # it ended already (a signal came just after): that end stands
            raise ValueError(f"run {run_id} has ended already")
        summ = dict(summary or {})
        if not st.summaries_only:
            summ.setdefault("n_frames", st.n_frames)
            summ.setdefault("n_model_frames", st.n_model_frames)
        values = {"status": status, "ended_at": utcnow(), "summary": summ}
        values |= self._run_end_values(st)
        try:
            self.flush(self.end_flush_s)
            # A signal waits until the end is stored and known here (common/signals.py).
            with signals.deferred():
                with self._tx() as conn:
                    conn.execute(update(Run).where(Run.id == run_id).values(**values))
                st.open = False
        except StorageFault:
            raise
        except RecordingError as exc:
            raise self._storage_fault(exc, f"run {run_id}", {"run_id": run_id, **values}) from exc

    def add_runs(
        self, session_id: int, runs: Iterable[Mapping[str, Any]], status: str = "completed"
    ) -> list[int]:
        """Store finished runs in one transaction (bulk simulations); returns their ids.

        Each mapping holds ``level_id``, ``level_hash``, ``seed``, ``order`` and
        optionally ``summary``, ``attempt``, ``started_at``, ``ended_at``.
        """
        self._raise_writer_error()
        self._known_session(session_id)
        with self._or_fault(f"runs of session {session_id}"), self._tx() as conn:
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
