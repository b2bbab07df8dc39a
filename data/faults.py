"""A storage fault at a level's end: rescue the participant's data, mark what still works.

Called by :class:`data.recorder.Recorder` when ``end_run`` or ``end_session`` cannot
get its rows into the database (the writer failed for good, or it could not
flush within ``end_flush_s`` through a transient fault such as a full disk), or when
the database file was deleted or replaced under it (:mod:`data.place`). In order:

1. the writer is stopped, giving a transient fault ``FAULT_GRACE_S`` more;
2. everything it still holds, plus how the run and every session of this recorder
   were to end (status, summary, frame count and checksum), goes to a rescue file
   next to the database (:func:`data.rescue_file.dump`), together with the identity of
   every run it touches (session uuid, position, attempt, level hash, seed). If the
   database file vanished, the rows already committed to it are read back through
   the place's anchor connection and saved as well, so the rescue holds every tick;
3. in one short transaction, the run and its session are marked *aborted*, with a
   ``storage_fault`` event naming the rescue file: if that works, the operator sees
   in the database what happened and which file to restore (``soclab db rescue``).
   A vanished file is not marked: a new connection would create an empty one;
4. a :class:`StorageFault` with one line saying all of this is returned.

These functions use the writer's and the place's public interface only; the
recorder passes what it knows about its open sessions and runs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from soclab.data.db import describe_error, display_url
from soclab.data.schema import Event, Run, Session, utcnow
from sqlalchemy import Engine, insert, update
from sqlalchemy.engine import URL

if TYPE_CHECKING:
    from soclab.data.place import Place
    from soclab.data.writer import Writer

#: How long the writer keeps retrying once a storage fault is declared.
FAULT_GRACE_S = 2.0


class RecordingError(RuntimeError):
    """The background writer could not store recorded data."""


class StorageFault(RecordingError):
    """The database could not be written at a run's or session's end; data went to a file.

    ``rescue_file`` is the file holding what was not stored (``None`` if even that
    failed); ``marked`` lists what could still be recorded in the database.
    """

    def __init__(self, message: str, rescue_file: Path | None, marked: list[str]) -> None:
        super().__init__(message)
        self.rescue_file = rescue_file
        self.marked = marked


def rescue_on_close(
    writer: Writer,
    place: Place,
    url: URL,
    failure: BaseException,
    identities: Mapping[int, Mapping[str, Any]],
    session_uuids: Mapping[int, str],
) -> StorageFault:
    """``close()`` could not write everything: rows still held go to a rescue file.

    If the database file vanished, the sessions' stored rows go with them (step 2).
    """
    from soclab.data import rescue_file
    from soclab.data.place import DatabaseGone

    gone = isinstance(writer.error, DatabaseGone) or any(
        isinstance(e, DatabaseGone) for e in (failure, failure.__cause__)
    )
    reason = describe_error(failure)
    whole: dict[str, Any] = {}
    if gone:
        try:
            whole = place.snapshot(sorted(session_uuids))
        except Exception as exc:  # noqa: BLE001 - reported in the line below
            reason += f"; the rows already stored could not be read back ({exc})"
    saved, path = "", None
    if writer.pending_rows() or whole:
        try:
            path = rescue_file.dump(
                writer.buffers,
                url,
                identities=identities,
                session_uuids=session_uuids,
                whole=whole,
                reason=f"close: {reason}",
            )
            saved = f"; unwritten rows saved to {path}"
        except OSError as exc:
            saved = f"; unwritten rows LOST: {exc}"
    return StorageFault(f"database {display_url(url)}: recording failed: {reason}{saved}", path, [])


def rescue_and_mark(
    writer: Writer,
    engine: Engine,
    place: Place,
    cause: BaseException,
    what: str,
    *,
    sessions: Sequence[int],
    runs: Sequence[Mapping[str, Any]],
    identities: Mapping[int, Mapping[str, Any]],
    session_uuids: Mapping[int, str],
) -> StorageFault:
    """Steps 1-4 of the module docstring.

    ``runs`` are the intended ends of the runs still open (``run_id``, status, ended
    time, summary, frame count and checksum); ``identities`` names every run this
    recorder started (:func:`data.rescue_file.run_identity`).
    """
    from soclab.data import rescue_file
    from soclab.data.place import DatabaseGone

    root = cause.__cause__ or cause
    gone = isinstance(root, DatabaseGone) or isinstance(writer.error, DatabaseGone)
    reason = str(writer.error) if gone and isinstance(writer.error, DatabaseGone) else None
    reason = reason or describe_error(root)
    try:
        writer.stop(FAULT_GRACE_S + 5.0, grace=FAULT_GRACE_S)
    except Exception:  # noqa: BLE001 - expected: the writer reports the same fault
        pass
    now = utcnow()
    ends = [{"session_id": sid, "status": "aborted", "ended_at": now} for sid in sessions]
    whole: dict[str, Any] = {}
    if gone:
        try:
            whole = place.snapshot(list(sessions))
        except Exception as exc:  # noqa: BLE001 - reported in the line below
            reason += f"; the rows already stored could not be read back ({exc})"
    path = None
    try:
        path = rescue_file.dump(
            writer.buffers,
            engine.url,
            runs=runs,
            sessions=ends,
            reason=f"{what}: {reason}",
            identities=identities,
            session_uuids=session_uuids,
            whole=whole,
        )
        saved = f"the participant's data is saved in {path} (restore: soclab db rescue {path})"
    except OSError as exc:
        saved = f"the unsaved data could not be written to a rescue file either: {exc}"
    marked = [] if gone else _mark(engine, runs, ends, f"{what}: {reason}", path)
    told = (
        "; marked " + ", ".join(marked) + " in the database"
        if marked
        else ("; nothing could be marked in the database")
    )
    where = display_url(engine.url)
    message = f"database {where}: cannot store {what} ({reason}); {saved}{told}"
    return StorageFault(message, path, marked)


def _mark(
    engine: Engine,
    runs: Sequence[Mapping[str, Any]],
    sessions: Sequence[Mapping[str, Any]],
    reason: str,
    path: Any,
) -> list[str]:
    """Mark runs and sessions aborted, with a ``storage_fault`` event; what was marked."""
    marked: list[str] = []
    payload = {"reason": reason, "rescue_file": None if path is None else str(path)}
    try:
        with engine.connect() as conn:
            conn.execution_options(sqlite_immediate=True)
            with conn.begin():
                for r in runs:
                    conn.execute(
                        update(Run)
                        .where(Run.id == r["run_id"])
                        .values(status="aborted", ended_at=r.get("ended_at", utcnow()))
                    )
                    marked.append(f"run {r['run_id']}")
                for s in sessions:
                    sid = s["session_id"]
                    conn.execute(
                        update(Session)
                        .where(Session.id == sid)
                        .values(status="aborted", ended_at=s["ended_at"])
                    )
                    conn.execute(
                        insert(Event).values(session_id=sid, kind="storage_fault", payload=payload)
                    )
                    marked.append(f"session {sid}")
                marked[:] = [m + " aborted" for m in marked]
    except Exception:  # noqa: BLE001 - the database is the thing that is failing
        return []
    finally:
        engine.dispose()
    return marked
