"""Rows that could not reach the database are saved to a rescue file, never dropped.

When the database cannot be written (a disk full for too long, a server that
stays down, a table that vanished, a SQLite file deleted under a running session),
the :class:`~data.recorder.Recorder` stops its writer and :func:`dump` writes what
it still holds as JSON: the frames, model frames, events and probe answers not yet
committed, and how the runs and sessions were to end (status, summary, frame count
and checksum). The file goes into ``soclab-rescue/`` **next to the database** (the
SQLite file's folder; for PostgreSQL the working directory), so the participant's
data stays with the study's data, not in a temporary folder that the system
empties. Only if that folder cannot be written is the working directory, then the
home directory, tried.

Format ``soclab-rescue-v3``. A file names what it belongs to, so that it cannot
be put into the wrong place (:mod:`data.rescue`): the database it was written for,
each session's uuid, and for every run it touches the run's *identity* (session
uuid, position in the session, attempt, level hash and seed; :func:`run_identity`).
If the database file itself vanished, ``whole`` holds every row of the sessions
read back from the vanished file (participant, session and run rows, frames, model
frames, events, probe answers), so that a new database can receive them all.
:func:`insert_missing` puts a file's frame rows in without doubling those already there.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol

from soclab.common.errors import BadInput
from soclab.common.safeload import MAX_RESCUE_BYTES, load_json
from soclab.data.columns import FRAME_COLUMNS, MODEL_FRAME_COLUMNS
from soclab.data.db import display_url, is_sqlite, sqlite_path
from soclab.data.jsonutil import to_jsonable
from sqlalchemy import Connection
from sqlalchemy.engine import URL

RESCUE_DIR = "soclab-rescue"
FORMAT = "soclab-rescue-v3"
#: Formats :func:`load` reads; files before v3 carry no run identities.
FORMATS = ("soclab-rescue-v2", FORMAT)


class Buffers(Protocol):
    """The writer's unwritten rows (:class:`data.writer._Buffers`)."""

    frames: list[tuple[Any, ...]]
    model_frames: list[tuple[Any, ...]]
    events: list[dict[str, Any]]
    probes: list[dict[str, Any]]


def run_identity(
    run_id: int,
    session_id: int,
    session_uuid: str,
    order: int,
    attempt: int,
    level_hash: str,
    seed: int,
) -> dict[str, Any]:
    """Who a run is, independent of the row id a database gave it."""
    return {
        "run_id": int(run_id),
        "session_id": int(session_id),
        "session_uuid": str(session_uuid),
        "order": int(order),
        "attempt": int(attempt),
        "level_hash": str(level_hash),
        "seed": int(seed),
    }


def rescue_dirs(url: URL) -> list[Path]:
    """Where a rescue file for ``url`` may go, best first (never the temp folder)."""
    dirs = []
    if is_sqlite(url):
        dirs.append(sqlite_path(url).parent / RESCUE_DIR)
    dirs += [Path.cwd() / RESCUE_DIR, Path.home() / RESCUE_DIR]
    return list(dict.fromkeys(dirs))


def plain(obj: Any) -> Any:
    """``obj`` as JSON data; datetimes as ISO text."""
    if isinstance(obj, datetime):
        return obj.isoformat()
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    return to_jsonable(obj)


def dump(
    buffers: Buffers,
    url: URL,
    *,
    runs: Sequence[Mapping[str, Any]] = (),
    sessions: Sequence[Mapping[str, Any]] = (),
    reason: str = "",
    identities: Mapping[int, Mapping[str, Any]] | None = None,
    session_uuids: Mapping[int, str] | None = None,
    whole: Mapping[str, Any] | None = None,
) -> Path:
    """Write unwritten rows and run/session ends to a new rescue file; returns its path."""
    uuids = {int(k): v for k, v in (session_uuids or {}).items()}
    for ident in (identities or {}).values():
        uuids.setdefault(int(ident["session_id"]), str(ident["session_uuid"]))
    doc = {
        "format": FORMAT,
        "id": str(uuid.uuid4()),
        "database": display_url(url),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "reason": reason,
        "session_uuids": {str(k): v for k, v in sorted(uuids.items())},
        "identities": [plain(dict(i)) for _, i in sorted((identities or {}).items())],
        "frame": {"columns": list(FRAME_COLUMNS), "rows": plain(buffers.frames)},
        "model_frame": {
            "columns": list(MODEL_FRAME_COLUMNS),
            "rows": plain(buffers.model_frames),
        },
        "event": plain(buffers.events),
        "probe_response": plain(buffers.probes),
        "runs": plain([dict(r) for r in runs]),
        "sessions": plain([dict(s) for s in sessions]),
        "whole": plain(dict(whole or {})),
    }
    text = json.dumps(doc)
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


def load(path: str | Path) -> dict[str, Any]:
    """Read a rescue file; ``BadInput`` naming the file if it is not one."""
    p = Path(path)
    doc = load_json(p, "rescue file", MAX_RESCUE_BYTES)
    if not isinstance(doc, dict) or "frame" not in doc or "event" not in doc:
        raise BadInput(f"rescue file {p}: not a soclab rescue file (no frame/event rows)")
    if doc.get("format", "soclab-rescue-v2") not in FORMATS:
        raise BadInput(f"rescue file {p}: unknown format {str(doc.get('format'))[:40]!r}")
    if "id" not in doc:  # the first files carried no id; their content is their identity
        doc["id"] = "sha256:" + hashlib.sha256(p.read_bytes()).hexdigest()
    doc.setdefault("runs", [])
    doc.setdefault("sessions", [])
    doc.setdefault("identities", [])
    doc.setdefault("session_uuids", {})
    doc.setdefault("whole", {})
    doc.setdefault("model_frame", {"columns": list(MODEL_FRAME_COLUMNS), "rows": []})
    doc.setdefault("probe_response", [])
    return doc


def insert_missing(
    conn: Connection, table: str, columns: Sequence[str], rows: Iterable[tuple[Any, ...]]
) -> int:
    """Insert tuples, skipping those whose primary key is already stored; returns rows added.

    Slower than :func:`data.writer.bulk_insert`; for restoring rescue files, which must be
    idempotent.
    """
    cols = ", ".join(f'"{c}"' for c in columns)
    marks = ", ".join(("%s" if conn.dialect.name == "postgresql" else "?") for _ in columns)
    tail = " ON CONFLICT DO NOTHING"
    verb = "INSERT" if conn.dialect.name == "postgresql" else "INSERT OR IGNORE"
    if conn.dialect.name != "postgresql":
        tail = ""
    data = list(rows)
    if not data:
        return 0
    raw = conn.connection.dbapi_connection
    assert raw is not None
    cur = raw.cursor()
    try:
        added = 0
        sql = f'{verb} INTO "{table}" ({cols}) VALUES ({marks}){tail}'
        for row in data:
            cur.execute(sql, tuple(row))
            added += max(cur.rowcount, 0)
    finally:
        cur.close()
    return added
