"""The one recording API shared by the participant app and the model.

Usage::

    from soclab.data.recorder import Recorder

    with Recorder(url=None) as rec:           # --db URL, else $SOCLAB_DB, else ./data/soclab.sqlite
        sid = rec.start_session(
            participant_code="P001", kind="human", mode="run", master_seed=1,
            config={...}, counterbalancing_cell=3, level_order=["a_cone_marked_light", ...],
            display={"width": 800, "height": 600, "refresh_hz": 59.95},
        )
        rid = rec.start_run(sid, level_id="a_cone_marked_light", level_hash="…", seed=123, order=0)
        rec.record_frames(rid, tick=0, t=0.0, x=400.0, y=0.0, input=0, drift=0.0,
                          crash=False, suspended=False)            # one tick, or numpy arrays
        rec.record_model_frames(rid, tick=..., ll_soc=..., hl_soc=..., k=..., f=..., pi=...,
                                drift_estimate=..., goal_x=..., strategy=..., field_size=...)
        rec.record_event(rid, 0, "key_down", payload={"key": "left"}, t_ns=time.perf_counter_ns())
        rec.record_probe(rid, tick=900, probe="p1", question="How much control…?",
                         scale="1-7", rating=5, rt_ms=1830.0, respondent="human")
        rec.end_run(rid, status="completed", summary={"crashes": 1})
        rec.end_session(sid, status="completed")

Resuming an interrupted participant session (same cell, level order and seeds)::

    info = rec.find_resumable("P001")          # None, or a data.lifecycle.ResumeInfo
    if info:
        rec.resume_session(info.session_id)
        rid = rec.start_run(info.session_id, level_id=info.next_level_id, level_hash=...,
                            seed=info.seeds.get(info.next_order, new_seed), order=info.next_order)

Bulk model simulations that keep summaries only::

    sid = rec.start_session(participant_code="M_full", kind="model", mode="sim", master_seed=7,
                            model_params={"k": 0.5, "threshold": 0.3}, summaries_only=True)
    rec.add_runs(sid, [{"level_id": ..., "level_hash": ..., "seed": s, "order": i,
                        "summary": {"crashes": 2}} for i, s in enumerate(seeds)])

Timing: ``record_frames``/``record_model_frames``/``record_event``/``record_probe``
only validate and enqueue (a few microseconds); a writer thread
(:mod:`data.writer`) commits at least every ``flush_interval`` seconds and at each
``end_run``/``end_session``/``flush``/``close``. The session/run start and end
calls and ``record_fit`` are synchronous: they happen between levels.

Errors: construction (and :meth:`Recorder.check`) raise ``levels.errors.BadInput``
for every database problem a user can cause, before anybody plays. A write that
fails later in the background is retried with the rows kept (lost connection,
lock, full disk) for up to ``fail_after`` seconds; a write that fails for good
raises :class:`RecordingError` on the next call, and ``close()`` saves rows it
could not write to a rescue file (:mod:`data.rescue`) instead of dropping them.
Misuse by calling code (ticks going backwards, unknown run ids) raises
``ValueError``.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import re
import socket
import threading
import uuid
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from soclab.common.errors import BadInput
from soclab.data import lifecycle
from soclab.data.db import describe_error, display_url
from soclab.data.lifecycle import ResumeInfo
from soclab.data.migrate import ensure_schema
from soclab.data.preflight import MIN_FREE_BYTES, open_for_recording, probe_write
from soclab.data.provenance import config_hash as hash_config
from soclab.data.provenance import git_commit, software_version
from soclab.data.schema import (
    PARTICIPANT_CODE_PATTERN,
    PARTICIPANT_KINDS,
    PROBE_SCALES,
    RESPONDENTS,
    RUN_STATUSES,
    SESSION_MODES,
    Event,
    Fit,
    Participant,
    Run,
    Session,
    utcnow,
)
from soclab.data.writer import Writer
from sqlalchemy import Connection, func, insert, select, update
from sqlalchemy.exc import DBAPIError, IntegrityError

_CODE_RE = re.compile(PARTICIPANT_CODE_PATTERN)
_SEED_MAX = 2**63
_SCALE_RANGE = {"1-7": (1.0, 7.0), "0-100": (0.0, 100.0)}

__all__ = ["Recorder", "RecordingError", "ResumeInfo", "check", "validate_participant_code"]


class RecordingError(RuntimeError):
    """The background writer could not store recorded data."""


def validate_participant_code(code: str) -> str:
    """Return ``code`` if it is a valid pseudonym (2–32 of A–Z a–z 0–9 _ -), else ``BadInput``."""
    if not isinstance(code, str) or not _CODE_RE.fullmatch(code):  # '$' allows a final \n
        raise BadInput(
            f"participant code {code!r} is invalid: use 2-32 letters, digits, '_' or '-' "
            "(a pseudonym, never a name)"
        )
    return code


def check(url: str | None = None) -> str:
    """Check that ``url`` can be recorded into (see :class:`Recorder`); returns it for display."""
    parsed, engine = open_for_recording(url)
    engine.dispose()
    return display_url(parsed)


@dataclass
class _SessionState:
    participant_code: str
    kind: str
    summaries_only: bool
    level_order: list[str]


@dataclass
class _RunState:
    session_id: int
    summaries_only: bool
    open: bool = True
    last_tick: int = -(2**62)
    last_model_tick: int = -(2**62)
    n_frames: int = 0
    n_model_frames: int = 0


def _seed(value: Any, what: str) -> int:
    try:
        seed = int(value)
    except (TypeError, ValueError):
        raise BadInput(f"{what} {value!r} is not an integer") from None
    if not 0 <= seed < _SEED_MAX:
        raise BadInput(f"{what} {seed} is outside [0, 2**63)")
    return seed


def _text(value: Any, what: str, max_len: int) -> str:
    """``value`` as text that fits its column on every backend (SQLite would not check)."""
    text = str(value)
    if not text or len(text) > max_len:
        raise BadInput(f"{what} {text!r} must be 1-{max_len} characters")
    return text


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"frame column {name} must be finite, got {value}")
    return value


def _opt_float(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else value


class Recorder:
    """Records sessions, runs, frames, model frames, events, probes and fits.

    ``url``: database URL (``None`` → ``$SOCLAB_DB`` → ``data/soclab.sqlite`` in the
    working directory). An empty database is built to the newest schema; an
    older or newer schema, or an unusable database, raises ``BadInput``.
    ``station`` names this testing station (default: the host name).
    ``flush_interval`` bounds how much recorded data a killed process can lose.
    ``heartbeat_interval`` and ``stale_after`` govern dead-session detection,
    which runs once here, on construction, and again in :meth:`find_resumable`.
    """

    def __init__(
        self,
        url: str | None = None,
        *,
        station: str | None = None,
        flush_interval: float = 0.5,
        heartbeat_interval: float = 2.0,
        stale_after: float = 10.0,
        min_free_bytes: int = MIN_FREE_BYTES,
        fail_after: float = 120.0,
    ) -> None:
        if flush_interval <= 0 or flush_interval > 1.0:
            raise ValueError(
                "flush_interval must be in (0, 1] s: at most 1 s of data may be at risk"
            )
        self.url, self.engine = open_for_recording(url, min_free_bytes=min_free_bytes)
        self.where = display_url(self.url)
        self.station = (station or socket.gethostname())[:64]
        self.stale_after = stale_after
        self._sessions: dict[int, _SessionState] = {}
        self._runs: dict[int, _RunState] = {}
        self._lock = threading.RLock()
        self._closed = False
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
        err = self._writer.error
        if err is not None:
            raise RecordingError(
                f"database {self.where}: recording failed: {describe_error(err)}"
            ) from err

    def _sync(self):  # -> Connection context manager
        """A connection in an immediate (write-locking) transaction."""
        conn = self.engine.connect()
        conn.execution_options(sqlite_immediate=True)
        return conn

    @contextlib.contextmanager
    def _tx(self) -> Iterator[Connection]:
        """One write transaction; driver errors become :class:`RecordingError`."""
        try:
            with self._lock, self._sync() as conn, conn.begin():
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

        Raises :class:`RecordingError` (after cleaning up) if buffered rows could
        not be written.
        """
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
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
            saved = ""
            if self._writer.pending_rows():
                from soclab.data import rescue

                try:
                    saved = (
                        f"; unwritten rows saved to {rescue.dump(self._writer.buffers, self.where)}"
                    )
                except OSError as exc:
                    saved = f"; unwritten rows LOST: {exc}"
            raise RecordingError(
                f"database {self.where}: recording failed: {describe_error(failure)}{saved}"
            ) from failure

    def mark_dead_sessions(self) -> list[int]:
        """Mark sessions whose process died as aborted (see :mod:`data.lifecycle`)."""
        with self._tx() as conn:
            return lifecycle.mark_dead_sessions(
                conn, station=self.station, stale_after=self.stale_after
            )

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

        ``display`` (humans): ``width``, ``height`` in px and the measured
        ``refresh_hz``; other keys are kept in ``session.display``.
        ``model_params`` (models): the model's parameters.
        ``summaries_only``: the session stores run summaries, no frames (models only).
        """
        self._raise_writer_error()
        code = validate_participant_code(participant_code)
        if kind not in PARTICIPANT_KINDS:
            raise BadInput(
                f"participant kind {kind!r} is not one of {', '.join(PARTICIPANT_KINDS)}"
            )
        if mode not in SESSION_MODES:
            raise BadInput(f"session mode {mode!r} is not one of {', '.join(SESSION_MODES)}")
        if kind == "human" and (mode == "sim" or summaries_only or model_params):
            raise BadInput(
                "a human session cannot be mode 'sim', summaries_only or carry model_params"
            )
        seed = _seed(master_seed, "master seed")
        order = [str(level) for level in level_order]
        disp = dict(display) if display else None
        cfg = dict(config) if config is not None else {}
        row = {
            "uuid": str(uuid.uuid4()),
            "mode": mode,
            "status": "running",
            "started_at": utcnow(),
            "heartbeat_at": utcnow(),
            "station": self.station,
            "pid": os.getpid(),
            "software_version": software_version(),
            "git_commit": git_commit(),
            "config_hash": hash_config(cfg),
            "config": cfg,
            "master_seed": seed,
            "counterbalancing_cell": None
            if counterbalancing_cell is None
            else int(counterbalancing_cell),
            "level_order": order,
            "display_width": _opt_int(disp, "width"),
            "display_height": _opt_int(disp, "height"),
            "refresh_hz": _opt_float(disp.get("refresh_hz")) if disp else None,
            "display": disp,
            "model_params": dict(model_params) if model_params is not None else None,
            "summaries_only": bool(summaries_only),
        }
        with self._tx() as conn:
            pid = self._participant_id(conn, code, kind)
            if kind == "human":
                self._refuse_parallel_session(conn, pid, code)
            sid = conn.execute(
                insert(Session).values(participant_id=pid, **row).returning(Session.id)
            ).scalar_one()
        self._sessions[sid] = _SessionState(code, kind, bool(summaries_only), order)
        self._writer.watch_session(sid)
        return sid

    def _participant_id(self, conn: Any, code: str, kind: str) -> int:
        found = conn.execute(
            select(Participant.id, Participant.kind).where(Participant.code == code)
        ).first()
        if found is None:
            try:
                with conn.begin_nested():
                    return conn.execute(
                        insert(Participant).values(code=code, kind=kind).returning(Participant.id)
                    ).scalar_one()
            except IntegrityError:  # created by another station meanwhile
                found = conn.execute(
                    select(Participant.id, Participant.kind).where(Participant.code == code)
                ).one()
        if found.kind != kind:
            raise BadInput(f"participant code {code!r} is already used by a {found.kind}")
        return found.id

    def _refuse_parallel_session(self, conn: Any, participant_id: int, code: str) -> None:
        live = conn.execute(
            select(Session.id, Session.station).where(
                Session.participant_id == participant_id, Session.status == "running"
            )
        ).first()
        if live is not None:
            raise BadInput(
                f"participant {code!r} already has a running session {live.id} "
                f"on station {live.station!r}"
            )

    def end_session(self, session_id: int, status: str = "completed") -> None:
        """Flush and close a session (*completed* or *aborted*); its open runs are aborted."""
        if status not in ("completed", "aborted"):
            raise ValueError(f"session status must be completed or aborted, not {status!r}")
        self._known_session(session_id)
        self.flush()
        self._finish_session(session_id, status)

    def _finish_session(self, session_id: int, status: str, reason: str | None = None) -> None:
        now = utcnow()
        with self._tx() as conn:
            conn.execute(
                update(Run)
                .where(Run.session_id == session_id, Run.status == "running")
                .values(status="aborted", ended_at=now)
            )
            conn.execute(
                update(Session)
                .where(Session.id == session_id)
                .values(status=status, ended_at=now, heartbeat_at=now)
            )
            if reason:
                conn.execute(
                    insert(Event).values(
                        session_id=session_id, kind="session_aborted", payload={"reason": reason}
                    )
                )
        self._writer.unwatch_session(session_id)
        self._sessions.pop(session_id, None)
        for st in self._runs.values():
            if st.session_id == session_id:
                st.open = False

    def _known_session(self, session_id: int) -> _SessionState:
        state = self._sessions.get(session_id)
        if state is None:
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
            sess = row
            code, kind = row.code, row.kind
            info = lifecycle.find_resumable(conn, code)
            if info is None or info.session_id != session_id:
                raise BadInput(
                    f"session {session_id} of {code!r} cannot be resumed "
                    f"(status {sess.status}; only the latest aborted session with levels left can)"
                )
            if not lifecycle.reopen_session(conn, session_id, station=self.station):
                raise BadInput(f"session {session_id} was resumed elsewhere meanwhile")
        self._sessions[session_id] = _SessionState(
            code, kind, bool(sess.summaries_only), list(info.level_order)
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
        level_id = _text(level_id, "level id", 64)
        level_hash = _text(level_hash, "level hash", 64)
        seed = _seed(seed, "run seed")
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
            prior = conn.execute(
                select(Run.attempt, Run.level_id, Run.seed)
                .where(Run.session_id == session_id, Run.order == order)
                .order_by(Run.attempt)
            ).all()
            if prior and (prior[0].level_id != level_id or prior[0].seed != seed):
                raise BadInput(
                    f"run order {order} of session {session_id} was first played as level "
                    f"{prior[0].level_id!r} with seed {prior[0].seed}; a new attempt must keep both"
                )
            attempt = prior[-1].attempt + 1 if prior else 0
            rid = conn.execute(
                insert(Run)
                .values(
                    session_id=session_id,
                    level_id=level_id,
                    level_hash=level_hash,
                    seed=seed,
                    order=order,
                    attempt=attempt,
                    status="running",
                    started_at=utcnow(),
                )
                .returning(Run.id)
            ).scalar_one()
        self._runs[rid] = _RunState(session_id, sess.summaries_only)
        return rid

    def end_run(
        self, run_id: int, status: str = "completed", summary: Mapping[str, Any] | None = None
    ) -> None:
        """Flush the run's rows, then store its status, end time and summary.

        ``summary`` is free JSON (crashes, strategy changes, dropped frames…);
        ``n_frames`` and ``n_model_frames`` (rows recorded) are added unless given.
        """
        if status not in RUN_STATUSES or status == "running":
            raise ValueError(f"run status must be completed or aborted, not {status!r}")
        st = self._run(run_id)
        self.flush()
        summ = dict(summary or {})
        if not st.summaries_only:
            summ.setdefault("n_frames", st.n_frames)
            summ.setdefault("n_model_frames", st.n_model_frames)
        with self._tx() as conn:
            conn.execute(
                update(Run)
                .where(Run.id == run_id)
                .values(status=status, ended_at=utcnow(), summary=summ)
            )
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
        now = utcnow()
        rows = []
        for spec in runs:
            rows.append(
                {
                    "session_id": session_id,
                    "level_id": _text(spec["level_id"], "level id", 64),
                    "level_hash": _text(spec["level_hash"], "level hash", 64),
                    "seed": _seed(spec["seed"], "run seed"),
                    "order": int(spec["order"]),
                    "attempt": int(spec.get("attempt", 0)),
                    "status": status,
                    "started_at": spec.get("started_at", now),
                    "ended_at": spec.get("ended_at", now),
                    "summary": dict(spec.get("summary") or {}),
                }
            )
        if not rows:
            return []
        with self._tx() as conn:
            try:
                result = conn.execute(
                    insert(Run).returning(Run.id, sort_by_parameter_order=True), rows
                )
            except IntegrityError as exc:
                raise BadInput(
                    f"session {session_id}: duplicate (order, attempt) in add_runs: "
                    f"{describe_error(exc)}"
                ) from None
            return [r[0] for r in result]

    def _run(self, run_id: int) -> _RunState:
        st = self._runs.get(run_id)
        if st is None:
            raise ValueError(f"run {run_id} was not started by this recorder")
        return st

    # -- per-tick recording (non-blocking) ------------------------------------------
    def record_frames(
        self,
        run_id: int,
        *,
        tick: Any,
        t: Any,
        x: Any,
        y: Any,
        input: Any,  # noqa: A002 - the column's name in SPEC §6
        drift: Any,
        crash: Any = False,
        suspended: Any = False,
    ) -> None:
        """Queue engine frames: scalars for one tick, or equal-length arrays for many.

        Ticks must increase strictly within a run. ``crash``/``suspended`` may be
        scalars that apply to every tick of an array batch.
        """
        st = self._runs.get(run_id)
        if st is None or not st.open or st.summaries_only or self._writer.error is not None:
            self._refuse(run_id, st, "frames")
        if isinstance(tick, (int, np.integer)):
            tick = int(tick)
            if tick <= st.last_tick:
                raise ValueError(f"run {run_id}: tick {tick} is not after tick {st.last_tick}")
            if input not in (-1, 0, 1):
                raise ValueError(f"run {run_id}: input must be -1, 0 or 1, not {input!r}")
            row = (
                run_id,
                tick,
                _finite("t", t),
                _finite("x", x),
                _finite("y", y),
                int(input),
                _finite("drift", drift),
                bool(crash),
                bool(suspended),
            )
            st.last_tick = tick
            st.n_frames += 1
            self._writer.put(("f", row))
            return
        ticks = _ticks(run_id, tick, st.last_tick)
        n = ticks.size
        if n == 0:
            return
        cols = [ticks]
        for name, value in (("t", t), ("x", x), ("y", y)):
            cols.append(_float_col(run_id, name, value, n, allow_nan=False))
        inp = _col(run_id, "input", input, n, np.int8)
        if not np.isin(inp, (-1, 0, 1)).all():
            raise ValueError(f"run {run_id}: input must be -1, 0 or 1")
        cols.append(inp)
        cols.append(_float_col(run_id, "drift", drift, n, allow_nan=False))
        cols.append(_col(run_id, "crash", crash, n, np.bool_))
        cols.append(_col(run_id, "suspended", suspended, n, np.bool_))
        st.last_tick = int(ticks[-1])
        st.n_frames += n
        self._writer.put(("F", (run_id, cols)))

    def record_model_frames(
        self,
        run_id: int,
        *,
        tick: Any,
        ll_soc: Any = None,
        hl_soc: Any = None,
        k: Any = None,
        f: Any = None,
        pi: Any = None,
        drift_estimate: Any = None,
        goal_x: Any = None,
        strategy: Any = None,
        field_size: Any = None,
    ) -> None:
        """Queue a model's per-tick internals (SPEC §4.5): scalars or arrays; NaN → NULL."""
        st = self._runs.get(run_id)
        if st is None or not st.open or st.summaries_only or self._writer.error is not None:
            self._refuse(run_id, st, "model frames")
        floats = (ll_soc, hl_soc, k, f, pi, drift_estimate, goal_x)
        if isinstance(tick, (int, np.integer)):
            tick = int(tick)
            if tick <= st.last_model_tick:
                raise ValueError(
                    f"run {run_id}: model tick {tick} is not after tick {st.last_model_tick}"
                )
            row = (
                run_id,
                tick,
                *(_opt_float(v) for v in floats),
                None if strategy is None else _text(strategy, "strategy", 16),
                None if field_size is None else int(field_size),
            )
            st.last_model_tick = tick
            st.n_model_frames += 1
            self._writer.put(("m", row))
            return
        ticks = _ticks(run_id, tick, st.last_model_tick)
        n = ticks.size
        if n == 0:
            return
        cols = [ticks]
        names = ("ll_soc", "hl_soc", "k", "f", "pi", "drift_estimate", "goal_x")
        for name, value in zip(names, floats, strict=True):
            cols.append(_float_col(run_id, name, np.nan if value is None else value, n))
        cols.append(_strategy_col(strategy, n))
        if field_size is None:
            cols.append(np.full(n, None, dtype=object))
        else:
            cols.append(_col(run_id, "field_size", field_size, n, np.int64))
        st.last_model_tick = int(ticks[-1])
        st.n_model_frames += n
        self._writer.put(("M", (run_id, cols)))

    def record_event(
        self,
        run_id: int | None,
        tick: int | None,
        kind: str,
        payload: Mapping[str, Any] | None = None,
        t_ns: int | None = None,
        session_id: int | None = None,
    ) -> None:
        """Queue an event; ``run_id=None`` with ``session_id`` for a session-level event."""
        if self._writer.error is not None:
            self._raise_writer_error()
        if run_id is not None:
            sid = self._run(run_id).session_id
        elif session_id is not None:
            self._known_session(session_id)
            sid = session_id
        else:
            raise ValueError("record_event needs a run_id or a session_id")
        self._writer.put(
            (
                "e",
                {
                    "session_id": sid,
                    "run_id": run_id,
                    "tick": None if tick is None else int(tick),
                    "kind": _text(kind, "event kind", 32),
                    "t_ns": None if t_ns is None else int(t_ns),
                    "payload": dict(payload) if payload is not None else None,
                },
            )
        )

    def record_probe(
        self,
        run_id: int,
        *,
        tick: int,
        probe: str,
        question: str,
        scale: str,
        rating: float,
        rt_ms: float | None = None,
        respondent: str = "human",
        ll_soc: float | None = None,
        hl_soc: float | None = None,
        marker_path: Sequence[Any] | None = None,
        t_ns: int | None = None,
    ) -> None:
        """Queue a probe answer (participant or model) on the ``1-7`` or ``0-100`` scale."""
        if self._writer.error is not None:
            self._raise_writer_error()
        self._run(run_id)
        if scale not in PROBE_SCALES:
            raise ValueError(f"probe scale must be one of {PROBE_SCALES}, not {scale!r}")
        if respondent not in RESPONDENTS:
            raise ValueError(f"respondent must be one of {RESPONDENTS}, not {respondent!r}")
        lo, hi = _SCALE_RANGE[scale]
        value = float(rating)
        if not lo <= value <= hi:
            raise ValueError(f"rating {value} is outside the {scale} scale")
        self._writer.put(
            (
                "p",
                {
                    "run_id": run_id,
                    "tick": int(tick),
                    "probe": _text(probe, "probe name", 64),
                    "question": str(question),
                    "scale": scale,
                    "rating": value,
                    "rt_ms": _opt_float(rt_ms),
                    "respondent": respondent,
                    "ll_soc": _opt_float(ll_soc),
                    "hl_soc": _opt_float(hl_soc),
                    "marker_path": list(marker_path) if marker_path is not None else None,
                    "t_ns": None if t_ns is None else int(t_ns),
                },
            )
        )

    def _refuse(self, run_id: int, st: _RunState | None, what: str) -> None:
        self._raise_writer_error()
        if st is None:
            raise ValueError(f"run {run_id} was not started by this recorder")
        if st.summaries_only:
            raise ValueError(f"run {run_id} belongs to a summaries-only session: no {what}")
        raise ValueError(f"run {run_id} has ended; cannot record {what}")

    # -- fits ----------------------------------------------------------------------
    def record_fit(
        self,
        participant_code: str,
        model_variant: str,
        method: str,
        params: Mapping[str, Any],
        uncertainty: Mapping[str, Any] | None = None,
        objective: float | None = None,
        loglik: float | None = None,
        aic: float | None = None,
        bic: float | None = None,
        n_simulations: int | None = None,
        run_ids: Sequence[int] | None = None,
        config: Mapping[str, Any] | None = None,
    ) -> int:
        """Store a per-participant fit (SPEC §7) for an existing participant; returns its id."""
        code = validate_participant_code(participant_code)
        with self._tx() as conn:
            pid = conn.execute(
                select(Participant.id).where(Participant.code == code)
            ).scalar_one_or_none()
            if pid is None:
                raise BadInput(f"participant {code!r} does not exist in {self.where}")
            return conn.execute(
                insert(Fit)
                .values(
                    participant_id=pid,
                    model_variant=_text(model_variant, "model variant", 32),
                    method=_text(method, "fit method", 64),
                    params=dict(params),
                    uncertainty=dict(uncertainty) if uncertainty is not None else None,
                    objective=_opt_float(objective),
                    loglik=_opt_float(loglik),
                    aic=_opt_float(aic),
                    bic=_opt_float(bic),
                    n_simulations=None if n_simulations is None else int(n_simulations),
                    run_ids=[int(r) for r in run_ids] if run_ids is not None else None,
                    config_hash=hash_config(dict(config)) if config is not None else None,
                    software_version=software_version(),
                    created_at=utcnow(),
                )
                .returning(Fit.id)
            ).scalar_one()

    def session_status(self, session_id: int) -> str | None:
        """The stored status of a session (``None`` if it does not exist)."""
        with self.engine.connect() as conn:
            return conn.execute(
                select(Session.status).where(Session.id == session_id)
            ).scalar_one_or_none()

    def count_sessions(self) -> int:
        """How many sessions the database holds."""
        with self.engine.connect() as conn:
            return conn.execute(select(func.count()).select_from(Session)).scalar_one()


# -- column helpers ------------------------------------------------------------------
def _opt_int(d: Mapping[str, Any] | None, key: str) -> int | None:
    if not d or d.get(key) is None:
        return None
    return int(d[key])


def _ticks(run_id: int, tick: Any, last: int) -> np.ndarray:
    ticks = np.array(tick, dtype=np.int64, copy=True).reshape(-1)
    if ticks.size and (ticks[0] <= last or (ticks.size > 1 and np.any(np.diff(ticks) <= 0))):
        raise ValueError(f"run {run_id}: ticks must increase strictly (last stored {last})")
    return ticks


def _col(run_id: int, name: str, value: Any, n: int, dtype: Any) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim == 0:
        return np.full(n, arr.item(), dtype=dtype)
    if arr.shape != (n,):
        raise ValueError(f"run {run_id}: column {name} has shape {arr.shape}, expected ({n},)")
    return arr.astype(dtype, copy=True)


def _float_col(run_id: int, name: str, value: Any, n: int, *, allow_nan: bool = True) -> np.ndarray:
    arr = _col(run_id, name, value, n, np.float64)
    if not allow_nan and not np.isfinite(arr).all():
        raise ValueError(f"run {run_id}: column {name} must be finite")
    return arr


def _strategy_col(strategy: Any, n: int) -> np.ndarray:
    if strategy is None or isinstance(strategy, str):
        return np.full(n, strategy, dtype=object)
    out = np.empty(n, dtype=object)
    values = list(strategy)
    if len(values) != n:
        raise ValueError(f"strategy column has {len(values)} values, expected {n}")
    out[:] = [
        None if v is None or (isinstance(v, float) and math.isnan(v)) else _text(v, "strategy", 16)
        for v in values
    ]
    return out
