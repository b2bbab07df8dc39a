"""Put a rescue file back into a database, only where it belongs (``soclab db rescue FILE``).

A rescue file (:mod:`data.rescue_file`) holds rows a recorder could not store.
:func:`restore` inserts them in one transaction, and refuses (``BadInput``, exit 2)
whatever could mix one participant's data with another's or rewrite what is final:

* every session of the file must be in the database with the same uuid, and every
  run it touches must be the same run: same session, position, attempt, level hash
  and seed. Row ids alone mean nothing in another database. A session that is not
  there is created only from a file that carries it whole (its database file
  vanished: :mod:`data.place`), with new ids;
* a *completed* session or run is never changed, a session that is *running* (it
  was resumed meanwhile, and is being recorded) is not touched, and no position
  gets a second completed run (a resume completed it since).

It is idempotent: the restore leaves a ``rescue_restored`` event with the file's
id, and restoring the same file again changes nothing (frames, keyed by run and
tick, are never doubled either). Runs and sessions get the end that could not be
stored; the digests of the sessions touched are recomputed (:mod:`data.integrity`).
"""

from __future__ import annotations

import socket
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

from soclab.common.errors import BadInput
from soclab.data.database import Database, as_database
from soclab.data.integrity import store_digest
from soclab.data.lifecycle import mark_dead_sessions
from soclab.data.rescue_file import insert_missing, load
from soclab.data.schema import Event, Participant, ProbeResponse, Run, Session
from sqlalchemy import Connection, DateTime, insert, select, update


def restore(path: str | Path, db: Database | str | None = None) -> dict[str, Any]:
    """Insert a rescue file into ``db`` once; returns counts (``already_restored`` if so)."""
    p = Path(path)
    doc = load(p)
    engine = as_database(db, write=True).engine
    try:
        with engine.connect() as conn:
            conn.execution_options(sqlite_immediate=True)
            with conn.begin():
                try:
                    return _Restore(conn, doc, p).run()
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    if isinstance(exc, BadInput):
                        raise
                    raise BadInput(
                        f"rescue file {p}: malformed ({type(exc).__name__}: {exc})"
                    ) from None
    finally:
        engine.dispose()


class _Restore:
    def __init__(self, conn: Connection, doc: dict[str, Any], path: Path) -> None:
        self.conn, self.doc, self.path = conn, doc, path
        self.sid: dict[int, int] = {}  # file's session id -> this database's
        self.rid: dict[int, int] = {}  # file's run id -> this database's
        self.created: set[int] = set()  # sessions (this database's ids) made from `whole`
        self.added: set[int] = set()  # runs (this database's ids) added from `whole`
        self.whole_runs: set[int] = set()  # the file's runs whose `whole` rows are restored

    def refuse(self, problem: str) -> BadInput:
        return BadInput(
            f"rescue file {self.path}: {problem} (the file was written for "
            f"{self.doc.get('database', 'an unnamed database')}); nothing restored"
        )

    def run(self) -> dict[str, Any]:
        doc = self.doc
        mark_dead_sessions(self.conn, station=socket.gethostname()[:64], stale_after=10.0)
        if doc["identities"] or doc["whole"]:
            self._match()
        else:
            self._match_by_id()  # a file written before runs carried their identity
        if not self.sid:
            raise self.refuse("it holds no rows")
        sessions = sorted(set(self.sid.values()))
        done = self._already_restored(sessions)
        if done is not None:
            return done
        touched = self._guard(sessions)
        if not touched:
            raise self.refuse("it holds no rows")
        counts: dict[str, Any] = {"already_restored": False, "rescue_id": doc["id"]}
        whole = doc["whole"] or {}
        for table in ("frame", "model_frame"):
            rows = [self._frame_row(r) for r in doc[table]["rows"]]
            rows += [
                self._frame_row(r)
                for r in (whole.get(table) or {}).get("rows", [])
                if int(r[0]) in self.whole_runs
            ]
            counts[table] = insert_missing(self.conn, table, doc[table]["columns"], rows)
        for table, model in (("event", Event), ("probe_response", ProbeResponse)):
            fresh = [self._remap(model, r) for r in doc[table]]
            kept = [
                self._remap(model, r)
                for r in whole.get(table, [])
                if (r.get("run_id") is None and self._row_session(r) in touched)
                or (r.get("run_id") is not None and int(r["run_id"]) in self.whole_runs)
            ]
            fresh += self._not_stored(model, kept)
            if fresh:
                self.conn.execute(insert(model), fresh)
            counts[table] = len(fresh)
        for r in doc["runs"]:
            values = {
                k: r[k] for k in ("status", "summary", "n_frames", "frames_checksum") if k in r
            }
            if r.get("ended_at"):
                values["ended_at"] = datetime.fromisoformat(r["ended_at"])
            self.conn.execute(
                update(Run).where(Run.id == self.rid[int(r["run_id"])]).values(**values)
            )
        for s in doc["sessions"]:
            values: dict[str, Any] = {"status": s["status"]}
            if s.get("ended_at"):
                values["ended_at"] = datetime.fromisoformat(s["ended_at"])
            self.conn.execute(
                update(Session)
                .where(Session.id == self.sid[int(s["session_id"])], Session.status != "completed")
                .values(**values)
            )
        counts["runs"], counts["sessions"] = len(doc["runs"]), len(doc["sessions"])
        counts["sessions_created"] = len(self.created)
        self.conn.execute(
            insert(Event).values(
                session_id=touched[0],
                kind="rescue_restored",
                payload={"rescue_id": doc["id"], "file": self.path.name, "counts": dict(counts)},
            )
        )
        for sid in touched:
            status = self.conn.execute(select(Session.status).where(Session.id == sid)).scalar_one()
            if status != "running":
                store_digest(self.conn, sid)
        return counts

    # -- which rows of this database the file's rows are -----------------------------
    def _match(self) -> None:
        doc, whole = self.doc, self.doc["whole"] or {}
        uuids = {int(k): str(v) for k, v in doc["session_uuids"].items()}
        for ident in doc["identities"]:
            uuids.setdefault(int(ident["session_id"]), str(ident["session_uuid"]))
        whole_sessions = {int(s["id"]): s for s in whole.get("session", [])}
        for s in whole_sessions.values():
            uuids.setdefault(int(s["id"]), str(s["uuid"]))
        for old, uid in sorted(uuids.items()):
            found = self.conn.execute(select(Session.id).where(Session.uuid == uid)).scalar()
            if found is not None:
                self.sid[old] = int(found)
            elif old in whole_sessions:
                self.sid[old] = self._create_session(whole_sessions[old], whole)
            else:
                raise self.refuse(f"session {uid} is not in this database")
        whole_runs = {int(r["id"]): r for r in whole.get("run", [])}
        for ident in doc["identities"]:
            self._match_run(ident, whole_row=whole_runs.get(int(ident["run_id"])))
        for r in whole.get("run", []):
            if int(r["id"]) not in self.rid:
                ident = {**r, "run_id": r["id"], "session_uuid": uuids[r["session_id"]]}
                self._match_run(ident, whole_row=r)
        for r in whole.get("run", []):
            rid = self.rid[int(r["id"])]
            status = self.conn.execute(select(Run.status).where(Run.id == rid)).scalar_one()
            sid = self.sid[int(r["session_id"])]
            if sid in self.created or rid in self.added or status != "completed":
                self.whole_runs.add(int(r["id"]))  # a completed run here keeps what it has
        referenced = {int(r[0]) for t in ("frame", "model_frame") for r in doc[t]["rows"]}
        referenced |= {int(r["run_id"]) for r in [*doc["probe_response"], *doc["runs"]]}
        referenced |= {int(e["run_id"]) for e in doc["event"] if e.get("run_id") is not None}
        unknown = sorted(referenced - set(self.rid))
        if unknown:
            raise self.refuse(f"rows of runs {unknown[:5]} name no run identity")
        for e in doc["event"]:
            if int(e["session_id"]) not in self.sid:
                raise self.refuse(f"an event names session {e['session_id']}, unknown to the file")

    def _match_run(
        self, ident: Mapping[str, Any], whole_row: Mapping[str, Any] | None = None
    ) -> None:
        old = int(ident["run_id"])
        sid = self.sid.get(int(ident["session_id"]))
        if sid is None:
            raise self.refuse(f"run {old} belongs to a session the file does not name")
        row = self.conn.execute(
            select(Run.id, Run.level_hash, Run.seed).where(
                Run.session_id == sid,
                Run.order == int(ident["order"]),
                Run.attempt == int(ident["attempt"]),
            )
        ).first()
        where = f"position {ident['order']}, attempt {ident['attempt']} of session {sid}"
        if row is None and whole_row is not None and sid not in self.created:
            # a database restored from a backup taken before this run: add it
            values = {k: v for k, v in whole_row.items() if k not in ("id", "session_id")}
            rid = self.conn.execute(
                insert(Run).values(session_id=sid, **_times(Run, values)).returning(Run.id)
            ).scalar_one()
            self.added.add(int(rid))
            self.rid[old] = int(rid)
            return
        if row is None:
            if sid in self.created:
                raise self.refuse(f"run {old} ({where}) is missing from the file's session rows")
            raise self.refuse(f"run {old} ({where}) is not in this database")
        if row.level_hash != ident["level_hash"] or int(row.seed) != int(ident["seed"]):
            raise self.refuse(
                f"run {old} does not match run {row.id} at {where}: level hash or seed differ"
            )
        self.rid[old] = int(row.id)

    def _match_by_id(self) -> None:
        doc = self.doc
        run_ids = {int(r[0]) for t in ("frame", "model_frame") for r in doc[t]["rows"]}
        run_ids |= {int(r["run_id"]) for r in [*doc["probe_response"], *doc["runs"]]}
        sids = {int(e["session_id"]) for e in doc["event"]}
        sids |= {int(s["session_id"]) for s in doc["sessions"]}
        if run_ids:
            found = dict(
                self.conn.execute(select(Run.id, Run.session_id).where(Run.id.in_(run_ids))).all()
            )
            missing = sorted(run_ids - set(found))
            if missing:
                raise self.refuse(f"runs {missing[:5]} do not exist in this database")
            sids |= set(found.values())
            self.rid = {r: r for r in run_ids}
        known = set(self.conn.execute(select(Session.id).where(Session.id.in_(sids))).scalars())
        if known != sids:
            raise self.refuse(f"sessions {sorted(sids - known)} do not exist here")
        self.sid = {s: s for s in sids}

    def _already_restored(self, sessions: list[int]) -> dict[str, Any] | None:
        marker = select(Event.id, Event.payload).where(
            Event.kind == "rescue_restored", Event.session_id.in_(sessions)
        )
        for eid, payload in self.conn.execute(marker).all():
            if isinstance(payload, dict) and payload.get("rescue_id") == self.doc["id"]:
                return {"already_restored": True, "rescue_id": self.doc["id"], "event_id": int(eid)}
        return None

    def _guard(self, sessions: list[int]) -> list[int]:
        """Never a completed session or run changed, a running one touched, a position doubled."""
        touched = {self.sid[int(s["session_id"])] for s in self.doc["sessions"]}
        touched |= {self.sid[int(e["session_id"])] for e in self.doc["event"]}
        for rid in self._touched():
            touched.add(self.conn.execute(select(Run.session_id).where(Run.id == rid)).scalar_one())
        for sid in sorted(touched & set(sessions)):
            if sid in self.created:
                continue
            status = self.conn.execute(select(Session.status).where(Session.id == sid)).scalar_one()
            if status == "completed":
                raise self.refuse(f"session {sid} is completed; a rescue never changes it")
            if status == "running":
                raise self.refuse(
                    f"session {sid} is running (resumed and being recorded); restore after it ends"
                )
        for rid in sorted(self._touched()):
            row = self.conn.execute(
                select(Run.status, Run.order, Run.session_id).where(Run.id == rid)
            ).one()
            if row.session_id in self.created or rid in self.added:
                continue
            if row.status == "completed":
                raise self.refuse(f"run {rid} is already completed; a rescue never changes it")
        whole_runs = (self.doc["whole"] or {}).get("run", [])
        ending = [r for r in self.doc["runs"] if r.get("status") == "completed"]
        ending += [
            {"run_id": r["id"]}
            for r in whole_runs
            if r.get("status") == "completed" and self.rid[int(r["id"])] in self.added
        ]
        for r in ending:
            rid = self.rid[int(r["run_id"])]
            row = self.conn.execute(select(Run.order, Run.session_id).where(Run.id == rid)).one()
            other = self.conn.execute(
                select(Run.id).where(
                    Run.session_id == row.session_id,
                    Run.order == row.order,
                    Run.status == "completed",
                    Run.id != rid,
                )
            ).scalar()
            if other is not None:
                raise self.refuse(
                    f"position {row.order} of session {row.session_id} was completed since, "
                    f"by run {other}; the file's run {r['run_id']} would complete it twice"
                )
        return sorted(touched | self.created)

    def _not_stored(self, model: Any, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The `whole` rows this database does not hold yet (a backup may hold some)."""
        if not rows:
            return []
        if model is Event:
            key = ("session_id", "run_id", "tick", "kind", "t_ns")
            where = Event.session_id.in_({r["session_id"] for r in rows})
        else:
            key = ("run_id", "tick", "probe")
            where = ProbeResponse.run_id.in_({r["run_id"] for r in rows})
        cols = [getattr(model, k) for k in key]
        have = {tuple(r) for r in self.conn.execute(select(*cols).where(where))}
        return [r for r in rows if tuple(r.get(k) for k in key) not in have]

    def _touched(self) -> set[int]:
        """This database's ids of the runs the file adds rows to or ends."""
        doc = self.doc
        old = set(self.whole_runs)
        old |= {int(r[0]) for t in ("frame", "model_frame") for r in doc[t]["rows"]}
        old |= {int(r["run_id"]) for r in [*doc["probe_response"], *doc["runs"]]}
        old |= {int(e["run_id"]) for e in doc["event"] if e.get("run_id") is not None}
        return {self.rid[r] for r in old}

    # -- rows with this database's ids ------------------------------------------------
    def sid_of_run(self, old_run: int) -> int | None:
        rid = self.rid.get(old_run)
        if rid is None:
            return None
        return self.conn.execute(select(Run.session_id).where(Run.id == rid)).scalar()

    def _row_session(self, row: Mapping[str, Any]) -> int | None:
        if "session_id" in row:
            return self.sid.get(int(row["session_id"]))
        return self.sid_of_run(int(row["run_id"]))

    def _frame_row(self, row: list[Any]) -> tuple[Any, ...]:
        return (self.rid[int(row[0])], *row[1:])

    def _remap(self, model: Any, row: Mapping[str, Any]) -> dict[str, Any]:
        cols = {c.name for c in model.__table__.columns} - {"id"}
        out = {k: v for k, v in row.items() if k in cols}
        if "session_id" in out:
            out["session_id"] = self.sid[int(out["session_id"])]
        if out.get("run_id") is not None:
            out["run_id"] = self.rid[int(out["run_id"])]
        return _times(model, out)

    def _create_session(self, s: Mapping[str, Any], whole: Mapping[str, Any]) -> int:
        """A vanished database's session, with its participant and runs, under new ids."""
        part = next(p for p in whole.get("participant", []) if p["id"] == s["participant_id"])
        row = self.conn.execute(
            select(Participant.id, Participant.kind).where(Participant.code == part["code"])
        ).first()
        if row is not None and row.kind != part["kind"]:
            raise self.refuse(
                f"participant {part['code']!r} is a {row.kind} here, not {part['kind']}"
            )
        pid = (
            row.id
            if row is not None
            else self.conn.execute(
                insert(Participant)
                .values(**_times(Participant, {k: v for k, v in part.items() if k != "id"}))
                .returning(Participant.id)
            ).scalar_one()
        )
        values = {k: v for k, v in s.items() if k not in ("id", "participant_id")}
        sid = self.conn.execute(
            insert(Session)
            .values(participant_id=pid, **_times(Session, values))
            .returning(Session.id)
        ).scalar_one()
        self.created.add(int(sid))
        for r in whole.get("run", []):
            if r["session_id"] != s["id"]:
                continue
            values = {k: v for k, v in r.items() if k not in ("id", "session_id")}
            self.conn.execute(insert(Run).values(session_id=sid, **_times(Run, values)))
        return int(sid)


def _times(model: Any, row: dict[str, Any]) -> dict[str, Any]:
    """ISO text back to datetimes for the table's time columns."""
    for col in model.__table__.columns:
        if isinstance(col.type, DateTime) and isinstance(row.get(col.name), str):
            row[col.name] = datetime.fromisoformat(row[col.name])
    return row
