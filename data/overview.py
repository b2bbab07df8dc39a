"""The operator's view of a database: integrity check, and sessions and runs as tables.

``soclab db check`` (:func:`check_database`): on SQLite, ``PRAGMA integrity_check``
(every page, index and constraint of the file); on PostgreSQL, which keeps its own
files consistent, a full read of every soclab table (a damaged page fails the
read) and a look for indexes left invalid by an interrupted build. On both, the
schema revision, and every finished run whose stored frames do not number what
``end_run`` stored (frames deleted afterwards).

``soclab db sessions`` and ``soclab db runs [--session N] [--participant P] [--kind K]``
(:func:`session_rows`, :func:`run_rows`) list what a RUN_ID or SESSION is for the
other commands, as rows of plain values (printed as a table or as JSON).
"""

from __future__ import annotations

import socket
import sqlite3
from pathlib import Path
from typing import Any

from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.database import Database, locate
from soclab.data.db import describe_error, is_sqlite, sqlite_path, sqlite_read_only, sqlite_ro_uri
from soclab.data.lifecycle import dead_sessions
from soclab.data.migrate import current_revision, head_revision
from soclab.data.schema import TABLES, Frame, Participant, Run, Session
from sqlalchemy import case, func, select, text
from sqlalchemy.exc import DBAPIError

#: A running session whose heartbeat is older than this is dead (the recorder's default).
STALE_AFTER_S = 10.0


def sqlite_integrity(path: str, *, quick: bool = False, limit: int = 20) -> list[str]:
    """SQLite's own check of the file: ``[]`` when it is sound, else its findings."""
    pragma = "quick_check" if quick else "integrity_check"
    try:
        ro = sqlite_read_only(Path(path))  # then its folder cannot take a -shm file either
        uri = sqlite_ro_uri(Path(path)) if ro else f"file:{path}?mode=ro"
        con = sqlite3.connect(uri, uri=True, timeout=30)
        try:
            rows = [r[0] for r in con.execute(f"PRAGMA {pragma}({int(limit)})")]
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        return [str(exc)]
    if rows == ["ok"]:
        return []
    # SQLite prefixes the first finding with "*** in database main ***" and a newline
    lines = [line.strip() for r in rows for line in str(r).splitlines()]
    return [line for line in lines if line and not line.startswith("***")]


def check_database(db: Database | str | None = None) -> dict[str, Any]:
    """Check the database ``db``; ``{"database", "backend", "problems", "checked"}``.

    A URL or None is located (not opened: a damaged file is checked before any read).
    """
    database = db if isinstance(db, Database) else Database.at(locate(db))
    parsed = database.url
    where = database.display_url
    problems: list[str] = []
    checked: list[str] = []
    if is_sqlite(parsed):
        path = sqlite_path(parsed)
        if not path.exists():
            raise BadInput(f"database {where}: no such file")
        found = sqlite_integrity(str(path))
        checked.append("PRAGMA integrity_check")
        problems += [f"SQLite integrity check: {line}" for line in found]
        if found:  # reading on through a damaged file tells nothing more
            return {
                "database": where,
                "backend": "sqlite",
                "problems": problems,
                "checked": checked,
            }
    engine = read.engine_for(database)
    try:
        with engine.connect() as conn:
            if not is_sqlite(parsed):
                for name in TABLES:
                    conn.execute(text(f'SELECT count(*) FROM "{name}"')).scalar_one()
                checked.append("full read of every table")
                invalid = conn.execute(
                    text("SELECT indexrelid::regclass::text FROM pg_index WHERE NOT indisvalid")
                ).scalars()
                problems += [f"index {ix} is invalid (rebuild it with REINDEX)" for ix in invalid]
                checked.append("index validity")
            rev = current_revision(conn)
            if rev != head_revision():
                problems.append(
                    f"schema revision {rev} is not this soclab's {head_revision()} "
                    "(run soclab db upgrade)"
                )
            checked.append("schema revision")
            problems += _frame_counts(conn)
            checked.append("frame counts of finished runs")
            for sid, reason, last in dead_sessions(
                conn, station=socket.gethostname()[:64], stale_after=STALE_AFTER_S
            ):
                problems.append(
                    f"session {sid} is marked running but nothing records it ({reason}, last "
                    f"sign of life {_time(last)}); the next soclab play marks it aborted"
                )
            checked.append("running sessions alive")
    except DBAPIError as exc:
        problems.append(describe_error(exc))
    backend = "sqlite" if is_sqlite(parsed) else "postgresql"
    return {"database": where, "backend": backend, "problems": problems, "checked": checked}


def _frame_counts(conn: Any) -> list[str]:
    counted = select(Frame.run_id, func.count().label("n")).group_by(Frame.run_id).subquery()
    rows = conn.execute(
        select(Run.id, Run.n_frames, func.coalesce(counted.c.n, 0))
        .outerjoin(counted, counted.c.run_id == Run.id)
        .where(Run.n_frames.is_not(None), Run.n_frames != func.coalesce(counted.c.n, 0))
        .order_by(Run.id)
    ).all()
    return [
        f"run {rid}: {found} frames stored, {n} recorded (soclab db verify its session)"
        for rid, n, found in rows
    ]


# ------------------------------------------------------------------------ listings
def session_rows(db: read.DbLike = None) -> list[dict[str, Any]]:
    """One row per session: id, participant, kind, mode, status, started, runs, levels."""
    runs = (
        select(
            Run.session_id,
            func.count().label("runs"),
            func.sum(case((Run.status == "completed", 1), else_=0)).label("done"),
        )
        .group_by(Run.session_id)
        .subquery()
    )
    stmt = (
        select(
            Session.id,
            Participant.code,
            Participant.kind,
            Session.mode,
            Session.status,
            Session.started_at,
            Session.ended_at,
            Session.level_order,
            func.coalesce(runs.c.runs, 0),
            func.coalesce(runs.c.done, 0),
            Session.digest,
        )
        .join(Participant, Participant.id == Session.participant_id)
        .outerjoin(runs, runs.c.session_id == Session.id)
        .order_by(Session.id)
    )
    df = read.fetch(stmt, db, "sessions")
    out = []
    for r in df.itertuples(index=False):
        levels = r[7] if isinstance(r[7], list) else []
        out.append(
            {
                "session": int(r[0]),
                "participant": str(r[1]),
                "kind": str(r[2]),
                "mode": str(r[3]),
                "status": str(r[4]),
                "started": _time(r[5]),
                "ended": _time(r[6]),
                "levels": len(levels),
                "runs": int(r[8]),
                "completed_runs": int(r[9] or 0),
                "digest": None if r[10] is None else str(r[10])[:12],
            }
        )
    return out


def run_rows(
    db: read.DbLike = None,
    participant: str | None = None,
    *,
    session: int | None = None,
    kind: str | None = None,
) -> list[dict[str, Any]]:
    """One row per run, with frames stored and recorded; only those of ``session``,
    ``participant`` and participant ``kind`` when given (``BadInput`` if one names nothing)."""
    counted = select(Frame.run_id, func.count().label("n")).group_by(Frame.run_id).subquery()
    stmt = (
        select(
            Run.id,
            Run.session_id,
            Participant.code,
            Participant.kind,
            Run.order,
            Run.attempt,
            Run.level_id,
            Run.seed,
            Run.status,
            Run.started_at,
            func.coalesce(counted.c.n, 0),
            Run.n_frames,
        )
        .join(Session, Session.id == Run.session_id)
        .join(Participant, Participant.id == Session.participant_id)
        .outerjoin(counted, counted.c.run_id == Run.id)
        .order_by(Run.id)
    )
    if participant is not None:
        from soclab.data.store import validate_participant_code

        stmt = stmt.where(Participant.code == validate_participant_code(participant))
    if session is not None:
        stmt = stmt.where(Run.session_id == int(session))
    if kind is not None:
        from soclab.data.schema import PARTICIPANT_KINDS

        if kind not in PARTICIPANT_KINDS:
            raise BadInput(
                f"--kind {kind!r}: unknown participant kind (kinds: {', '.join(PARTICIPANT_KINDS)})"
            )
        stmt = stmt.where(Participant.kind == kind)
    df = read.fetch(stmt, db, "runs")
    if participant is not None and df.empty:
        known = read.fetch(select(Participant.id).where(Participant.code == participant), db)
        if known.empty:
            raise BadInput(f"--participant {participant}: no such participant in the database")
    if session is not None and df.empty:
        known = read.fetch(select(Session.id).where(Session.id == int(session)), db)
        if known.empty:
            raise BadInput(f"--session {session}: no such session in the database")
    return [
        {
            "run": int(r[0]),
            "session": int(r[1]),
            "participant": str(r[2]),
            "kind": str(r[3]),
            "order": int(r[4]),
            "attempt": int(r[5]),
            "level": str(r[6]),
            "seed": int(r[7]),
            "status": str(r[8]),
            "started": _time(r[9]),
            "frames": int(r[10]),
            "recorded": None if r[11] is None or r[11] != r[11] else int(r[11]),
        }
        for r in df.itertuples(index=False)
    ]


def _time(value: Any) -> str | None:
    if value is None or value != value:
        return None
    stamp = str(value)
    return stamp[:19].replace("T", " ")


def format_table(rows: list[dict[str, Any]], empty: str) -> str:
    """Rows as a plain fixed-width table (no dependency), or ``empty`` if there are none."""
    if not rows:
        return empty
    cols = list(rows[0])
    cells = [[("-" if r[c] is None else str(r[c])) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)).rstrip()]
    for row in cells:
        lines.append("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
    return "\n".join(lines)
