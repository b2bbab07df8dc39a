"""A storage fault at a level's end: rescue the participant's data, mark what still works.

Called by :class:`data.recorder.Recorder` when ``end_run`` or ``end_session`` cannot
get its rows into the database (the writer failed for good, or it could not
flush within ``end_flush_s`` through a transient fault such as a full disk). In
order:

1. the writer is stopped, giving a transient fault ``FAULT_GRACE_S`` more;
2. everything it still holds, plus how the run and every session of this recorder
   were to end (status, summary, frame count and checksum), goes to a rescue file
   next to the database (:func:`data.rescue.dump`);
3. in one short transaction, the run and its session are marked *aborted*, with a
   ``storage_fault`` event naming the rescue file: if that works, the operator sees
   in the database what happened and which file to restore (``soclab db rescue``);
4. a :class:`~data.recorder.StorageFault` with one line saying all of this is returned.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from soclab.data.db import describe_error
from soclab.data.schema import Event, Run, Session, utcnow
from sqlalchemy import insert, update

if TYPE_CHECKING:
    from soclab.data.recorder import Recorder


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


def rescue_on_close(rec: Recorder, failure: BaseException) -> RecordingError:
    """``close()`` could not write everything: rows still held go to a rescue file."""
    from soclab.data import rescue

    saved = ""
    if rec._writer.pending_rows():
        try:
            saved = f"; unwritten rows saved to {rescue.dump(rec._writer.buffers, rec.url)}"
        except OSError as exc:
            saved = f"; unwritten rows LOST: {exc}"
    return RecordingError(
        f"database {rec.where}: recording failed: {describe_error(failure)}{saved}"
    )


def rescue_and_mark(
    rec: Recorder, cause: BaseException, what: str, run_end: dict[str, Any] | None
) -> StorageFault:
    """Steps 1-4 of the module docstring; ``run_end`` is the run's intended end, if any."""
    from soclab.data import rescue
    from soclab.data.recorder import FAULT_GRACE_S

    reason = describe_error(cause.__cause__ or cause)
    try:
        rec._writer.barrier(FAULT_GRACE_S + 5.0, stop=True, grace=FAULT_GRACE_S)
    except Exception:  # noqa: BLE001 - expected: the writer reports the same fault
        pass
    rec._writer.join(timeout=5.0)
    now = utcnow()
    runs = [dict(run_end)] if run_end else []
    sessions = [{"session_id": sid, "status": "aborted", "ended_at": now} for sid in rec._sessions]
    for rid, st in rec._runs.items():
        if st.open and not (run_end and run_end["run_id"] == rid):
            runs.append(
                {"run_id": rid, "status": "aborted", "ended_at": now, **rec._run_end_values(st)}
            )
    path = None
    try:
        path = rescue.dump(
            rec._writer.buffers,
            rec.url,
            runs=runs,
            sessions=sessions,
            reason=f"{what}: {reason}",
        )
        saved = f"the participant's data is saved in {path} (restore: soclab db rescue {path})"
    except OSError as exc:
        saved = f"the unsaved data could not be written to a rescue file either: {exc}"
    marked = _mark(rec, runs, sessions, f"{what}: {reason}", path)
    told = (
        "; marked " + ", ".join(marked) + " in the database"
        if marked
        else ("; nothing could be marked in the database")
    )
    message = f"database {rec.where}: cannot store {what} ({reason}); {saved}{told}"
    return StorageFault(message, path, marked)


def _mark(
    rec: Recorder,
    runs: list[dict[str, Any]],
    sessions: list[dict[str, Any]],
    reason: str,
    path: Any,
) -> list[str]:
    """Mark runs and sessions aborted, with a ``storage_fault`` event; what was marked."""
    marked: list[str] = []
    payload = {"reason": reason, "rescue_file": None if path is None else str(path)}
    try:
        with rec.engine.connect() as conn:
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
        rec.engine.dispose()
    return marked
