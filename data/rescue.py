"""Rows that could not reach the database are saved to a rescue file, never dropped.

When the database cannot be written (a disk full for too long, a server that
stays down, a table that vanished), the :class:`~data.recorder.Recorder` stops
its writer and :func:`dump` writes what it still holds as JSON: the frames, model
frames, events and probe answers not yet committed, and how the runs and sessions
were to end (status, summary, frame count and checksum). The file goes into
``soclab-rescue/`` **next to the database** (the SQLite file's folder; for
PostgreSQL the working directory), so the participant's data stays with the
study's data, not in a temporary folder that the system empties. Only if that
folder cannot be written is the working directory, then the home directory, tried.

:func:`restore` (``soclab db rescue FILE``) puts a rescue file into a database once
it works again, in one transaction. It is idempotent: every file carries an id,
the restore leaves a ``rescue_restored`` event with it, and restoring the same
file again changes nothing (frames, keyed by run and tick, are never doubled
either). Runs and sessions get the end that could not be stored, and the digests
of the sessions touched are recomputed (:mod:`data.integrity`).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol

from soclab.common.errors import BadInput
from soclab.data.columns import FRAME_COLUMNS, MODEL_FRAME_COLUMNS
from soclab.data.database import Database, as_database
from soclab.data.db import display_url, is_sqlite, sqlite_path
from soclab.data.integrity import store_digest
from soclab.data.jsonutil import to_jsonable
from soclab.data.schema import Event, ProbeResponse, Run, Session
from soclab.data.writer import insert_missing
from sqlalchemy import Connection, insert, select, update
from sqlalchemy.engine import URL

RESCUE_DIR = "soclab-rescue"
FORMAT = "soclab-rescue-v2"


class Buffers(Protocol):
    """The writer's unwritten rows (:class:`data.writer._Buffers`)."""

    frames: list[tuple[Any, ...]]
    model_frames: list[tuple[Any, ...]]
    events: list[dict[str, Any]]
    probes: list[dict[str, Any]]


def rescue_dirs(url: URL) -> list[Path]:
    """Where a rescue file for ``url`` may go, best first (never the temp folder)."""
    dirs = []
    if is_sqlite(url):
        dirs.append(sqlite_path(url).parent / RESCUE_DIR)
    dirs += [Path.cwd() / RESCUE_DIR, Path.home() / RESCUE_DIR]
    return list(dict.fromkeys(dirs))


def dump(
    buffers: Buffers,
    url: URL,
    *,
    runs: Sequence[Mapping[str, Any]] = (),
    sessions: Sequence[Mapping[str, Any]] = (),
    reason: str = "",
) -> Path:
    """Write unwritten rows and run/session ends to a new rescue file; returns its path."""
    doc = {
        "format": FORMAT,
        "id": str(uuid.uuid4()),
        "database": display_url(url),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "reason": reason,
        "frame": {"columns": list(FRAME_COLUMNS), "rows": to_jsonable(buffers.frames)},
        "model_frame": {
            "columns": list(MODEL_FRAME_COLUMNS),
            "rows": to_jsonable(buffers.model_frames),
        },
        "event": to_jsonable(buffers.events),
        "probe_response": to_jsonable(buffers.probes),
        "runs": to_jsonable([_iso_times(r) for r in runs]),
        "sessions": to_jsonable([_iso_times(s) for s in sessions]),
    }
    text = json.dumps(doc, default=_iso)
    name = (
        f"rescue-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{os.getpid()}-{doc['id'][:8]}.json"
    )
    errors = []
    for base in rescue_dirs(url):
        try:
            base.mkdir(parents=True, exist_ok=True)
            path = base / name
            tmp = path.with_suffix(".part")
            with open(tmp, "w") as fh:  # written whole, then renamed: never half a file
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            tmp.replace(path)
            return path
        except OSError as exc:
            errors.append(f"{base}: {exc.strerror or exc}")
    raise OSError(f"cannot write a rescue file anywhere ({'; '.join(errors)})")


def _iso_times(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v.isoformat() if isinstance(v, datetime) else v for k, v in row.items()}


def _iso(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.isoformat()
    raise TypeError(f"cannot store {type(value).__name__} in a rescue file")


def load(path: str | Path) -> dict[str, Any]:
    """Read a rescue file (either format); ``BadInput`` naming the file if it is not one."""
    p = Path(path)
    try:
        raw = p.read_bytes()
        doc = json.loads(raw)
    except OSError as exc:
        raise BadInput(f"rescue file {p}: {exc.strerror or exc}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise BadInput(f"rescue file {p}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or "frame" not in doc or "event" not in doc:
        raise BadInput(f"rescue file {p}: not a soclab rescue file (no frame/event rows)")
    # Files of the first format carry no id; their content is their identity.
    doc.setdefault("id", "sha256:" + hashlib.sha256(raw).hexdigest())
    doc.setdefault("runs", [])
    doc.setdefault("sessions", [])
    doc.setdefault("model_frame", {"columns": list(MODEL_FRAME_COLUMNS), "rows": []})
    doc.setdefault("probe_response", [])
    return doc


def restore(path: str | Path, db: Database | str | None = None) -> dict[str, Any]:
    """Insert a rescue file into ``db`` once; returns counts (``already_restored`` if so)."""
    doc = load(path)
    engine = as_database(db, write=True).engine
    try:
        with engine.connect() as conn:
            conn.execution_options(sqlite_immediate=True)
            with conn.begin():
                return _restore(conn, doc, Path(path))
    finally:
        engine.dispose()


def _restore(conn: Connection, doc: dict[str, Any], path: Path) -> dict[str, Any]:
    sessions = _sessions_of(conn, doc, path)
    marker = select(Event.id).where(Event.kind == "rescue_restored", Event.session_id.in_(sessions))
    for eid, payload in conn.execute(
        select(Event.id, Event.payload).where(Event.id.in_(marker))
    ).all():
        if isinstance(payload, dict) and payload.get("rescue_id") == doc["id"]:
            return {"already_restored": True, "rescue_id": doc["id"], "event_id": int(eid)}
    counts: dict[str, Any] = {"already_restored": False, "rescue_id": doc["id"]}
    for table in ("frame", "model_frame"):
        rows = [tuple(r) for r in doc[table]["rows"]]
        counts[table] = insert_missing(conn, table, doc[table]["columns"], rows)
    for table, model in (("event", Event), ("probe_response", ProbeResponse)):
        if doc[table]:
            conn.execute(insert(model), [_unjson(model, r) for r in doc[table]])
        counts[table] = len(doc[table])
    for r in doc["runs"]:
        values = {k: r[k] for k in ("status", "summary", "n_frames", "frames_checksum") if k in r}
        if r.get("ended_at"):
            values["ended_at"] = datetime.fromisoformat(r["ended_at"])
        conn.execute(update(Run).where(Run.id == int(r["run_id"])).values(**values))
    for s in doc["sessions"]:
        values = {"status": s["status"]}
        if s.get("ended_at"):
            values["ended_at"] = datetime.fromisoformat(s["ended_at"])
        conn.execute(
            update(Session)
            .where(Session.id == int(s["session_id"]), Session.status != "running")
            .values(**values)
        )
    counts["runs"], counts["sessions"] = len(doc["runs"]), len(doc["sessions"])
    first = min(sessions)
    conn.execute(
        insert(Event).values(
            session_id=first,
            kind="rescue_restored",
            payload={"rescue_id": doc["id"], "file": path.name, "counts": dict(counts)},
        )
    )
    for sid in sessions:
        status = conn.execute(select(Session.status).where(Session.id == sid)).scalar_one()
        if status != "running":
            store_digest(conn, sid)
    return counts


def _sessions_of(conn: Connection, doc: dict[str, Any], path: Path) -> list[int]:
    """The sessions a rescue file's rows belong to (they must exist in this database)."""
    run_ids = {int(r[0]) for t in ("frame", "model_frame") for r in doc[t]["rows"]}
    run_ids |= {int(r["run_id"]) for r in doc["probe_response"]}
    run_ids |= {int(r["run_id"]) for r in doc["runs"]}
    sids = {int(e["session_id"]) for e in doc["event"]}
    sids |= {int(s["session_id"]) for s in doc["sessions"]}
    if run_ids:
        found = dict(conn.execute(select(Run.id, Run.session_id).where(Run.id.in_(run_ids))).all())
        missing = sorted(run_ids - set(found))
        if missing:
            raise BadInput(
                f"rescue file {path}: runs {missing[:5]} do not exist in this database "
                "(restore it into the database it was written for)"
            )
        sids |= set(found.values())
    if not sids:
        raise BadInput(f"rescue file {path}: holds no rows")
    known = set(conn.execute(select(Session.id).where(Session.id.in_(sids))).scalars())
    if known != sids:
        raise BadInput(f"rescue file {path}: sessions {sorted(sids - known)} do not exist here")
    return sorted(sids)


def _unjson(model: Any, row: Mapping[str, Any]) -> dict[str, Any]:
    """A rescued event/probe row with only the table's columns (and no id)."""
    cols = {c.name for c in model.__table__.columns} - {"id"}
    return {k: v for k, v in row.items() if k in cols}
