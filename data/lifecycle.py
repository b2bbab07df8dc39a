"""Session lifecycle: running → completed | aborted, dead-session detection, resume.

A session's writer thread stamps ``session.heartbeat_at`` every few seconds. A
session still marked *running* is taken for dead, and marked *aborted*, when

* its heartbeat is older than ``stale_after`` seconds (default 10 s; station
  clocks are assumed to be NTP-synchronised), or
* it was recorded on this same station by a process that no longer exists (so a
  station that restarts after a crash need not wait for the heartbeat to age).

Its runs still *running* become *aborted* too; their frames stay. A participant
session that was aborted before its last level can be resumed: the same session
row continues (same counterbalancing cell, level order, master seed), and the
unfinished level is started again as a new attempt (``run.attempt`` + 1) with the
seed of its first attempt.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

from soclab.data.integrity import store_digest
from soclab.data.schema import Event, Participant, Run, Session, utcnow
from sqlalchemy import Connection, insert, select, update


@dataclass(frozen=True)
class ResumeInfo:
    """What a resumed participant session keeps, and where it continues."""

    session_id: int
    participant_code: str
    mode: str
    master_seed: int
    counterbalancing_cell: int | None
    level_order: list[str]
    config_hash: str
    completed_orders: list[int]
    next_order: int
    seeds: dict[int, int] = field(default_factory=dict)
    runs: list[dict[str, Any]] = field(default_factory=list)

    @property
    def next_level_id(self) -> str:
        """The level the participant plays next."""
        return self.level_order[self.next_order]


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this machine."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _naive_utc(dt: datetime | None) -> datetime | None:
    """UTC without tzinfo: PostgreSQL hands back aware times, SQLite naive UTC."""
    if dt is None:
        return None
    if dt.tzinfo is not None:
        dt = dt.astimezone(UTC)
    return dt.replace(tzinfo=None)


def dead_sessions(
    conn: Connection, *, station: str, stale_after: float
) -> list[tuple[int, str, datetime | None]]:
    """Sessions marked running whose process is gone: (id, reason, last sign of life)."""
    now = utcnow()
    cutoff = _naive_utc(now - timedelta(seconds=stale_after))
    rows = conn.execute(
        select(
            Session.id, Session.heartbeat_at, Session.started_at, Session.station, Session.pid
        ).where(Session.status == "running")
    ).all()
    dead: list[tuple[int, str, datetime | None]] = []
    for sid, beat, started, st, pid in rows:
        last = beat or started
        if last is not None and _naive_utc(last) < cutoff:
            dead.append((sid, "stale heartbeat", last))
        elif st == station and pid is not None and pid != os.getpid() and not pid_alive(pid):
            dead.append((sid, "process gone", last))
    return dead


def mark_dead_sessions(conn: Connection, *, station: str, stale_after: float) -> list[int]:
    """Mark running sessions whose process is gone as aborted; returns their ids."""
    now = utcnow()
    dead = dead_sessions(conn, station=station, stale_after=stale_after)
    for sid, reason, last in dead:
        changed = conn.execute(
            update(Session)
            .where(Session.id == sid, Session.status == "running")
            .values(status="aborted", ended_at=last or now)
        ).rowcount
        if not changed:  # another station got there first
            continue
        conn.execute(
            update(Run)
            .where(Run.session_id == sid, Run.status == "running")
            .values(status="aborted", ended_at=last or now)
        )
        conn.execute(
            insert(Event).values(
                session_id=sid,
                kind="session_aborted",
                payload={"reason": reason, "detected_by": station},
            )
        )
        store_digest(conn, sid)  # what the dead session left is covered from now on
    return [sid for sid, _, _ in dead]


def find_resumable(conn: Connection, participant_code: str) -> ResumeInfo | None:
    """The participant's latest session if it was aborted before its last level."""
    row = conn.execute(
        select(*Session.__table__.columns)
        .join(Participant, Participant.id == Session.participant_id)
        .where(Participant.code == participant_code)
        .order_by(Session.started_at.desc(), Session.id.desc())
        .limit(1)
    ).first()
    if row is None or row.status != "aborted" or row.mode == "sim":
        return None
    runs = conn.execute(
        select(Run.id, Run.order, Run.attempt, Run.level_id, Run.seed, Run.status)
        .where(Run.session_id == row.id)
        .order_by(Run.order, Run.attempt)
    ).all()
    completed = sorted({r.order for r in runs if r.status == "completed"})
    order = list(row.level_order or [])
    remaining = [i for i in range(len(order)) if i not in completed]
    if not remaining:
        return None
    seeds: dict[int, int] = {}
    for r in runs:
        seeds.setdefault(r.order, r.seed)
    return ResumeInfo(
        session_id=row.id,
        participant_code=participant_code,
        mode=row.mode,
        master_seed=row.master_seed,
        counterbalancing_cell=row.counterbalancing_cell,
        level_order=order,
        config_hash=row.config_hash,
        completed_orders=completed,
        next_order=remaining[0],
        seeds=seeds,
        runs=[r._asdict() for r in runs],
    )


def reopen_session(conn: Connection, session_id: int, *, station: str) -> bool:
    """Set an aborted session running again for this process; False if not aborted."""
    changed = conn.execute(
        update(Session)
        .where(Session.id == session_id, Session.status == "aborted")
        .values(
            status="running", ended_at=None, heartbeat_at=utcnow(), station=station, pid=os.getpid()
        )
    ).rowcount
    if changed:
        conn.execute(
            insert(Event).values(
                session_id=session_id, kind="session_resumed", payload={"station": station}
            )
        )
    return bool(changed)
