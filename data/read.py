"""Read recorded data as pandas DataFrames, the same way on SQLite and PostgreSQL.

Every function takes ``db``: the command's :class:`data.database.Database`
(opened once by :func:`data.database.open_database`), or an existing SQLAlchemy
``Engine``; a URL or ``None`` (the participants' database, located as
:func:`data.database.locate` says) is opened once and cached. Reading never
creates or migrates a database, and on SQLite (WAL) it does not block a recorder
writing at the same time.

Column types are fixed by the schema, not by what the driver happens to return,
so that results compare equal across backends and after an export round trip:
integers ``int64`` (``Int64`` when nullable), floats ``float64``, booleans
``bool``, text pandas ``str``, timestamps tz-aware UTC, JSON columns Python
objects (dict/list/None).
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd
from soclab.common.errors import BadInput
from soclab.data.database import Database, as_database, locate
from soclab.data.db import describe_error, display_url
from soclab.data.schema import (
    Base,
    Event,
    Fit,
    Frame,
    ModelFrame,
    Participant,
    ProbeResponse,
    Run,
    Session,
)
from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Engine,
    Float,
    Integer,
    Select,
    SmallInteger,
    Table,
    and_,
    func,
    select,
)
from sqlalchemy.exc import DBAPIError
from sqlalchemy.sql.type_api import TypeEngine

#: What readers take: the command's Database, an Engine, or a URL / None opened here.
DbLike = Database | Engine | str | None

_opened: dict[str, Database] = {}
_opened_lock = threading.Lock()


def engine_for(db: DbLike = None) -> Engine:
    """An engine for reading ``db``; a URL or None is opened once per process and cached."""
    if isinstance(db, Engine):
        return db
    if isinstance(db, Database):
        db.check_readable()
        return db.engine
    key = locate(db).url
    with _opened_lock:
        database = _opened.get(key)
        if database is None:
            database = as_database(db)
            _opened[key] = database
        return database.engine


def dispose() -> None:
    """Close every cached reader connection."""
    with _opened_lock:
        for database in _opened.values():
            database.dispose()
        _opened.clear()


# -- typing of columns ---------------------------------------------------------------
def _base_type(t: TypeEngine[Any]) -> TypeEngine[Any]:
    return getattr(t, "impl_instance", None) or t


def column_kinds(table: Table) -> dict[str, str]:
    """Map each column to one of int, Int, float, bool, datetime, json, str."""
    kinds: dict[str, str] = {}
    for col in table.columns:
        t = _base_type(col.type)
        if isinstance(t, JSON):
            kinds[col.name] = "json"
        elif isinstance(t, Boolean):
            kinds[col.name] = "bool"
        elif isinstance(t, (Integer, BigInteger, SmallInteger)):
            kinds[col.name] = "Int" if col.nullable else "int"
        elif isinstance(t, Float):
            kinds[col.name] = "float"
        elif isinstance(t, DateTime):
            kinds[col.name] = "datetime"
        else:
            kinds[col.name] = "str"
    return kinds


def coerce(df: pd.DataFrame, kinds: dict[str, str]) -> pd.DataFrame:
    """Give ``df``'s known columns their canonical dtypes (see module docstring)."""
    out = df.copy()
    for name, kind in kinds.items():
        if name not in out.columns:
            continue
        s = out[name]
        if kind in ("int", "Int", "float"):
            s = _numeric(name, s, kind)
        if kind == "int":
            out[name] = s.astype("int64")
        elif kind == "Int":
            out[name] = pd.array(s.tolist(), dtype="Int64") if len(s) else s.astype("Int64")
        elif kind == "float":
            out[name] = s.astype("float64")
        elif kind == "bool":
            out[name] = s.map(_as_bool).astype("bool") if s.dtype == object else s.astype("bool")
        elif kind == "datetime":
            out[name] = pd.to_datetime(s, utc=True, format="ISO8601").astype("datetime64[us, UTC]")
        elif kind == "json":
            out[name] = pd.Series([_none_if_na(v) for v in s], index=s.index, dtype=object)
        else:
            out[name] = s.astype("str")
    return out


def _numeric(name: str, s: pd.Series, kind: str) -> pd.Series:
    """``s`` as numbers; a stored value that is not one (a tampered row) is ``BadInput``."""
    if s.dtype.kind in "iufb":
        return s
    num = pd.to_numeric(s, errors="coerce")
    bad = num.isna() & s.notna()
    if kind != "float":
        bad |= num.notna() & (num != num.round())
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise BadInput(
            f"column {name} holds {s.iloc[i]!r} (row {i + 1}), which is not "
            f"{'a number' if kind == 'float' else 'a whole number'}: the database was altered"
        )
    return num


def _as_bool(v: Any) -> bool:
    if isinstance(v, str):
        return v.strip().lower() in ("true", "t", "1")
    return bool(v)


def _none_if_na(v: Any) -> Any:
    if v is None:
        return None
    if isinstance(v, float) and v != v:
        return None
    return v


def table_kinds(name: str) -> dict[str, str]:
    """Canonical column kinds of a schema table by name."""
    return column_kinds(Base.metadata.tables[name])


def fetch(stmt: Select[Any], db: DbLike, what: str = "query") -> pd.DataFrame:
    """Run ``stmt`` as it comes from the driver; every database fault is one ``BadInput`` line.

    A corrupt SQLite file, a vanished table or a JSON column whose text no longer
    parses (the database was edited by hand) would otherwise end every read
    command in a traceback.
    """
    engine = engine_for(db)
    try:
        with engine.connect() as conn:
            result = conn.execute(stmt)
            return pd.DataFrame(result.all(), columns=list(result.keys()))
    except DBAPIError as exc:
        raise BadInput(f"database {display_url(engine.url)}: {describe_error(exc)}") from None
    except ValueError as exc:  # json.JSONDecodeError from a JSON column's result processor
        raise BadInput(
            f"database {display_url(engine.url)}: {what}: a stored JSON value is invalid ({exc})"
        ) from None


def query(
    stmt: Select[Any], db: DbLike, kinds: dict[str, str], what: str = "query"
) -> pd.DataFrame:
    """Run ``stmt`` and return a DataFrame with canonical dtypes (``BadInput`` on bad data)."""
    df = fetch(stmt, db, what)
    try:
        return coerce(df, kinds)
    except BadInput as exc:
        where = display_url(engine_for(db).url)
        raise BadInput(f"database {where}: {what}: {exc}") from None


def _ids(value: int | Iterable[int] | None) -> list[int] | None:
    if value is None:
        return None
    if isinstance(value, int | np.integer):  # a run id straight from a DataFrame is np.int64
        return [int(value)]
    return [int(v) for v in value]


def _table_query(model: Any, order: list[Any], **filters: list[int] | None) -> Select[Any]:
    stmt = select(*model.__table__.columns)
    conds = [getattr(model, k).in_(v) for k, v in filters.items() if v is not None]
    if conds:
        stmt = stmt.where(and_(*conds))
    return stmt.order_by(*order)


# -- public readers ------------------------------------------------------------------
def participants(db: DbLike = None) -> pd.DataFrame:
    """All participants (codes and kinds; no names exist anywhere)."""
    stmt = _table_query(Participant, [Participant.id])
    return query(stmt, db, table_kinds("participant"), "table participant")


def sessions(db: DbLike = None) -> pd.DataFrame:
    """All sessions with their provenance, plus ``participant_code`` and ``participant_kind``."""
    stmt = (
        select(
            *Session.__table__.columns,
            Participant.code.label("participant_code"),
            Participant.kind.label("participant_kind"),
        )
        .join(Participant, Participant.id == Session.participant_id)
        .order_by(Session.id)
    )
    kinds = table_kinds("session") | {"participant_code": "str", "participant_kind": "str"}
    return query(stmt, db, kinds, "table session")


def runs(db: DbLike = None, session_id: int | Iterable[int] | None = None) -> pd.DataFrame:
    """Runs (optionally of some sessions), ordered by session, order and attempt."""
    stmt = _table_query(
        Run, [Run.session_id, Run.order, Run.attempt, Run.id], session_id=_ids(session_id)
    )
    return query(stmt, db, table_kinds("run"), "table run")


def frames(run_id: int | Iterable[int] | None = None, db: DbLike = None) -> pd.DataFrame:
    """Engine frames of one run, several runs, or all runs, ordered by run and tick."""
    stmt = _table_query(Frame, [Frame.run_id, Frame.tick], run_id=_ids(run_id))
    return query(stmt, db, table_kinds("frame"), "table frame")


def model_frames(run_id: int | Iterable[int] | None = None, db: DbLike = None) -> pd.DataFrame:
    """Model internals per tick, ordered by run and tick."""
    stmt = _table_query(ModelFrame, [ModelFrame.run_id, ModelFrame.tick], run_id=_ids(run_id))
    return query(stmt, db, table_kinds("model_frame"), "table model_frame")


def events(
    run_id: int | Iterable[int] | None = None,
    db: DbLike = None,
    session_id: int | Iterable[int] | None = None,
) -> pd.DataFrame:
    """Events, optionally of some runs and/or sessions, in recording order."""
    stmt = _table_query(Event, [Event.id], run_id=_ids(run_id), session_id=_ids(session_id))
    return query(stmt, db, table_kinds("event"), "table event")


def probes(run_id: int | Iterable[int] | None = None, db: DbLike = None) -> pd.DataFrame:
    """Probe responses (participants' and models'), in recording order."""
    stmt = _table_query(ProbeResponse, [ProbeResponse.id], run_id=_ids(run_id))
    return query(stmt, db, table_kinds("probe_response"), "table probe_response")


def fits(db: DbLike = None) -> pd.DataFrame:
    """Model fits, with ``participant_code``."""
    stmt = (
        select(*Fit.__table__.columns, Participant.code.label("participant_code"))
        .join(Participant, Participant.id == Fit.participant_id)
        .order_by(Fit.id)
    )
    return query(stmt, db, table_kinds("fit") | {"participant_code": "str"}, "table fit")


def table(name: str, db: DbLike = None) -> pd.DataFrame:
    """A whole schema table by name, ordered by its primary key."""
    tbl = Base.metadata.tables[name]
    stmt = select(*tbl.columns).order_by(*tbl.primary_key.columns)
    return query(stmt, db, column_kinds(tbl), f"table {name}")


RUN_SUMMARY_KINDS = {
    "run_id": "int",
    "session_id": "int",
    "participant_code": "str",
    "participant_kind": "str",
    "mode": "str",
    "level_id": "str",
    "level_hash": "str",
    "seed": "int",
    "order": "int",
    "attempt": "int",
    "status": "str",
    "started_at": "datetime",
    "ended_at": "datetime",
    "duration_s": "float",
    "n_frames": "int",
    "n_model_frames": "int",
    "n_events": "int",
    "n_probes": "int",
    "crash_frames": "int",
    "mean_rating": "float",
}


def run_summary(db: DbLike = None) -> pd.DataFrame:
    """One tidy row per run: identity, counts from the tables, and ``summary.*`` columns.

    ``n_frames`` etc. are counted in the database; ``summary.n_frames`` is what the
    recorder was given, so the two agreeing shows that no frame was lost.
    """

    def counted(model: Any, name: str, where: Any = None) -> Any:
        sub = select(model.run_id, func.count().label(name))
        if where is not None:
            sub = sub.where(where)
        return sub.group_by(model.run_id).subquery()

    nf = counted(Frame, "n")
    nm = counted(ModelFrame, "n")
    ne = counted(Event, "n")
    npb = counted(ProbeResponse, "n")
    nc = counted(Frame, "n", Frame.crash.is_(True))
    rating = (
        select(ProbeResponse.run_id, func.avg(ProbeResponse.rating).label("r"))
        .group_by(ProbeResponse.run_id)
        .subquery()
    )
    stmt = (
        select(
            Run.id.label("run_id"),
            Run.session_id,
            Participant.code.label("participant_code"),
            Participant.kind.label("participant_kind"),
            Session.mode,
            Run.level_id,
            Run.level_hash,
            Run.seed,
            Run.order,
            Run.attempt,
            Run.status,
            Run.started_at,
            Run.ended_at,
            func.coalesce(nf.c.n, 0).label("n_frames"),
            func.coalesce(nm.c.n, 0).label("n_model_frames"),
            func.coalesce(ne.c.n, 0).label("n_events"),
            func.coalesce(npb.c.n, 0).label("n_probes"),
            func.coalesce(nc.c.n, 0).label("crash_frames"),
            rating.c.r.label("mean_rating"),
            Run.summary,
        )
        .join(Session, Session.id == Run.session_id)
        .join(Participant, Participant.id == Session.participant_id)
        .outerjoin(nf, nf.c.run_id == Run.id)
        .outerjoin(nm, nm.c.run_id == Run.id)
        .outerjoin(ne, ne.c.run_id == Run.id)
        .outerjoin(npb, npb.c.run_id == Run.id)
        .outerjoin(nc, nc.c.run_id == Run.id)
        .outerjoin(rating, rating.c.run_id == Run.id)
        .order_by(Run.session_id, Run.order, Run.attempt, Run.id)
    )
    df = fetch(stmt, db, "run summary")
    summary = df.pop("summary") if "summary" in df else pd.Series(dtype=object)
    try:
        df = coerce(df, RUN_SUMMARY_KINDS)
    except BadInput as exc:
        raise BadInput(f"database {display_url(engine_for(db).url)}: run summary: {exc}") from None
    df.insert(
        df.columns.get_loc("ended_at") + 1,
        "duration_s",
        (df["ended_at"] - df["started_at"]).dt.total_seconds(),
    )
    flat = pd.json_normalize([s if isinstance(s, dict) else {} for s in summary], sep=".")
    flat.columns = [f"summary.{c}" for c in flat.columns]
    flat.index = df.index
    return pd.concat([df, flat], axis=1)


# -- small queries -------------------------------------------------------------------
def session_status(session_id: int, db: DbLike = None) -> str | None:
    """The stored status of a session (``None`` if it does not exist)."""
    df = fetch(select(Session.status).where(Session.id == int(session_id)), db, "session status")
    return None if df.empty else str(df.iloc[0, 0])


def count_sessions(db: DbLike = None) -> int:
    """How many sessions the database holds."""
    return int(fetch(select(func.count()).select_from(Session), db, "session count").iloc[0, 0])


#: What analyses use unless asked otherwise: people only (docs/design.md §6).
DEFAULT_KINDS = ("human",)


def analysed_kinds(include: Iterable[str] | None = None) -> tuple[str, ...]:
    """``human`` plus the kinds named in ``include`` (``--include bot,model``); BadInput if unknown."""
    from soclab.data.schema import PARTICIPANT_KINDS

    extra = [str(k).strip() for k in (include or ()) if str(k).strip()]
    unknown = [k for k in extra if k not in PARTICIPANT_KINDS]
    if unknown:
        raise BadInput(
            f"--include {','.join(extra)}: unknown participant kind {unknown[0]!r} "
            f"(kinds: {', '.join(PARTICIPANT_KINDS)})"
        )
    return tuple(dict.fromkeys([*DEFAULT_KINDS, *extra]))
