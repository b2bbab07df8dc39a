"""Tamper evidence: per-run frame checksums and a per-session digest, and their check.

``end_run`` stores each run's frame count and checksum (:mod:`data.columns`). When
a session ends (completed, aborted, or found dead), :func:`store_digest` stores a
digest of everything else a participant produced in it: the runs (with those
counts and checksums), every event and every probe answer. ``soclab db verify
SESSION`` (:func:`verify_session`) recomputes both from the database, and the
session's config hash from its stored config, and names what disagrees
(docs/design.md §7).

Digest scheme ``soclab-session-v1``: SHA-256 over the scheme name and one line of
canonical JSON (sorted keys, no spaces, :func:`data.jsonutil.dumps_canonical`) per
record, in this order: the session's identity (uuid, participant code and kind,
mode, master seed, counterbalancing cell, level order, config hash), then its runs
by id (id, order, attempt, level id and hash, seed, status, n_frames, frames
checksum, summary), its events by id (id, run id, tick, kind, t_ns, payload) and
its probe answers by id (every column). Timestamps are left out: SQLite and
PostgreSQL hand them back differently, and a changed time is no changed result.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from soclab.common.errors import BadInput
from soclab.data.columns import FRAME_DATA_COLUMNS, FrameDigest
from soclab.data.jsonutil import dumps_canonical
from soclab.data.provenance import config_hash
from soclab.data.schema import Event, Frame, Participant, ProbeResponse, Run, Session
from sqlalchemy import Connection, Engine, func, select, update
from sqlalchemy.exc import DBAPIError

DIGEST_SCHEME = "soclab-session-v1"
#: The largest id a row can have (a signed 64-bit integer on both backends).
MAX_ID = 2**63 - 1

_SESSION_COLS = (
    Session.uuid,
    Participant.code,
    Participant.kind,
    Session.mode,
    Session.master_seed,
    Session.counterbalancing_cell,
    Session.level_order,
    Session.config_hash,
)
_RUN_COLS = (
    Run.id,
    Run.order,
    Run.attempt,
    Run.level_id,
    Run.level_hash,
    Run.seed,
    Run.status,
    Run.n_frames,
    Run.frames_checksum,
    Run.summary,
)
_EVENT_COLS = (Event.id, Event.run_id, Event.tick, Event.kind, Event.t_ns, Event.payload)


def _records(conn: Connection, session_id: int) -> Iterable[list[Any]]:
    sess = conn.execute(
        select(*_SESSION_COLS)
        .join(Participant, Participant.id == Session.participant_id)
        .where(Session.id == session_id)
    ).first()
    if sess is None:
        raise BadInput(f"session {session_id} does not exist")
    yield ["session", *sess]
    for row in conn.execute(
        select(*_RUN_COLS).where(Run.session_id == session_id).order_by(Run.id)
    ):
        yield ["run", *row]
    events = select(*_EVENT_COLS).where(Event.session_id == session_id).order_by(Event.id)
    for row in conn.execute(events):
        yield ["event", *row]
    probes = (
        select(*ProbeResponse.__table__.columns)
        .join(Run, Run.id == ProbeResponse.run_id)
        .where(Run.session_id == session_id)
        .order_by(ProbeResponse.id)
    )
    for row in conn.execute(probes):
        yield ["probe", *row]


def session_digest(conn: Connection, session_id: int) -> str:
    """The ``soclab-session-v1`` digest of a session as the database holds it now."""
    h = hashlib.sha256(DIGEST_SCHEME.encode())
    for record in _records(conn, session_id):
        h.update(dumps_canonical(record).encode())
        h.update(b"\n")
    return h.hexdigest()


def store_digest(conn: Connection, session_id: int) -> str:
    """Compute and store the session's digest (inside the caller's transaction)."""
    digest = session_digest(conn, session_id)
    conn.execute(update(Session).where(Session.id == session_id).values(digest=digest))
    return digest


# ---------------------------------------------------------------------- verification
@dataclass
class RunCheck:
    """One run's stored frames against the count and checksum stored at its end."""

    run_id: int
    status: str
    n_frames_stored: int | None
    n_frames_found: int
    checksum_stored: str | None
    checksum_found: str | None
    problems: list[str] = field(default_factory=list)


@dataclass
class SessionCheck:
    """The outcome of ``soclab db verify SESSION``."""

    session_id: int
    participant_code: str
    status: str
    digest_stored: str | None
    digest_found: str | None
    runs: list[RunCheck]
    problems: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        return asdict(self) | {"ok": self.ok, "digest_scheme": DIGEST_SCHEME}


def check_run_frames(conn: Connection, run_id: int) -> tuple[int, str | None, list[str]]:
    """Count and checksum the run's stored frames; problems with their values, if any."""
    digest = FrameDigest()
    problems: list[str] = []
    cols = [getattr(Frame, n) for n in FRAME_DATA_COLUMNS]
    result = conn.execute(select(*cols).where(Frame.run_id == run_id).order_by(Frame.tick))
    expected: int | None = None
    while batch := result.fetchmany(50_000):
        try:
            digest.add_columns([list(c) for c in zip(*batch, strict=True)])
        except (TypeError, ValueError) as exc:
            problems.append(
                f"run {run_id}: a stored frame value is not of its column's type ({exc})"
            )
            return digest.n, None, problems
        ticks = [r[0] for r in batch]
        expected = ticks[0] if expected is None else expected
        for i, t in enumerate(ticks):
            if t != expected + i:
                problems.append(
                    f"run {run_id}: frame ticks jump from {expected + i - 1} to {t} (frames missing)"
                )
                break
        expected = ticks[-1] + 1
    return digest.n, digest.hexdigest(), problems


def verify_session(engine: Engine, session: str, where: str) -> SessionCheck:
    """Recompute the digest and every run's frame checksum of ``session`` (id or uuid)."""
    try:
        with engine.connect() as conn:
            return _verify(conn, session, where)
    except BadInput:
        raise
    except DBAPIError as exc:
        from soclab.data.db import describe_error

        raise BadInput(f"database {where}: {describe_error(exc)}") from None
    except ValueError as exc:  # a JSON column whose text no longer parses
        raise BadInput(
            f"database {where}: session {session}: stored value is invalid: {exc}"
        ) from None


def _verify(conn: Connection, session: str, where: str) -> SessionCheck:
    shown = session if len(session) <= 40 else session[:37] + "..."
    if session.isdigit() and not 0 < int(session) <= MAX_ID:
        raise BadInput(f"database {where}: session {shown} does not exist (ids are 1..{MAX_ID})")
    cond = Session.id == int(session) if session.isdigit() else Session.uuid == session
    row = conn.execute(
        select(
            Session.id,
            Session.status,
            Session.digest,
            Session.config,
            Session.config_hash,
            Participant.code,
        )
        .join(Participant, Participant.id == Session.participant_id)
        .where(cond)
    ).first()
    if row is None:
        raise BadInput(f"database {where}: session {shown} does not exist")
    sid = int(row.id)
    problems: list[str] = []
    found_config = config_hash(row.config if row.config is not None else {})
    if found_config != row.config_hash:
        problems.append(
            f"session {sid}: its config (agent, seeds, conditions, master seed) differs from "
            f"what was recorded (config hash {str(row.config_hash)[:12]}…, now "
            f"{found_config[:12]}…)"
        )
    found = session_digest(conn, sid)
    if row.digest is None:
        if row.status == "running":
            problems.append(f"session {sid} is still running: it has no digest yet")
        else:
            problems.append(
                f"session {sid} has no stored digest (it ended before soclab stored digests)"
            )
    elif row.digest != found:
        problems.append(
            f"session {sid}: its runs, events or probe answers differ from what was stored "
            f"when it ended (digest {row.digest[:12]}…, now {found[:12]}…)"
        )
    counts = dict(
        conn.execute(
            select(Frame.run_id, func.count())
            .join(Run, Run.id == Frame.run_id)
            .where(Run.session_id == sid)
            .group_by(Frame.run_id)
        ).all()
    )
    runs: list[RunCheck] = []
    for r in conn.execute(
        select(Run.id, Run.status, Run.n_frames, Run.frames_checksum)
        .where(Run.session_id == sid)
        .order_by(Run.id)
    ):
        check = RunCheck(int(r.id), str(r.status), r.n_frames, int(counts.get(r.id, 0)), None, None)
        check.checksum_stored = r.frames_checksum
        if r.frames_checksum is not None or counts.get(r.id):
            n, checksum, bad = check_run_frames(conn, int(r.id))
            check.checksum_found = checksum
            check.problems += bad
        check.problems += run_problems(
            int(r.id), r.n_frames, r.frames_checksum, check.n_frames_found, check.checksum_found
        )
        problems += check.problems
        runs.append(check)
    return SessionCheck(sid, str(row.code), str(row.status), row.digest, found, runs, problems)


def run_problems(
    run_id: int,
    n_stored: int | None,
    checksum_stored: str | None,
    n_found: int,
    checksum_found: str | None,
) -> list[str]:
    """What disagrees between a run's stored count/checksum and its frames (replay uses it)."""
    out: list[str] = []
    if n_stored is not None and n_found != n_stored:
        if n_found < n_stored:
            out.append(
                f"run {run_id}: {n_stored - n_found} of its {n_stored} recorded frames are "
                f"missing ({n_found} stored)"
                if n_found
                else f"run {run_id}: all {n_stored} recorded frames are missing"
            )
        else:
            out.append(f"run {run_id}: {n_found} frames stored but {n_stored} were recorded")
    elif (
        checksum_stored is not None
        and checksum_found is not None
        and checksum_stored != checksum_found
    ):
        out.append(
            f"run {run_id}: its frames differ from those recorded (frame checksum "
            f"{checksum_stored[:12]}… stored, {checksum_found[:12]}… found)"
        )
    return out
