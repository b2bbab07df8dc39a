"""The one database schema for participants and models (docs/design.md §6).

A human run and a model run share every table. They differ only in
``participant.kind``, ``session.model_params`` and the presence of ``model_frame``
rows. Every session carries its provenance (software version, git commit, config
hash, master seed, counterbalancing cell, level order, display or model
parameters), so a run can be re-simulated and audited years later.

Conventions:

* Timestamps are UTC. PostgreSQL stores them with time zone; SQLite stores naive
  UTC text, and :mod:`data.read` hands both back as tz-aware UTC.
* ``frame`` and ``model_frame`` are keyed by ``(run_id, tick)``; ticks are the
  60 Hz game clock (docs/design.md §1). They are written with Core bulk inserts (or COPY on
  PostgreSQL) by :mod:`data.writer`, never row by row through the ORM.
* Seeds are stored as signed 64-bit integers, so they must lie in [0, 2**63).
* Changing anything here needs a new Alembic revision in ``data/migrations``; a
  test compares this metadata with the migrated database on both backends.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    MetaData,
    SmallInteger,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

# Stable constraint names, so that migrations can refer to them on both backends.
NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

#: JSON everywhere; JSONB on PostgreSQL so that analysis can index into it.
#: Python None is stored as SQL NULL (not JSON ``null``), so "no value" is one thing.
JSONType = JSON(none_as_null=True).with_variant(JSONB(none_as_null=True), "postgresql")
#: A 64-bit surrogate key that is still SQLite's auto-incrementing ROWID.
BigId = BigInteger().with_variant(Integer(), "sqlite")

#: ``bot`` is the app's scripted player (``play --agent bot``): rehearsal data, kept
#: apart from people; ``model`` is the cognitive model (docs/design.md §6).
PARTICIPANT_KINDS = ("human", "bot", "model")
SESSION_MODES = ("pilot", "run", "sim")
SESSION_STATUSES = ("running", "completed", "aborted")
RUN_STATUSES = ("running", "completed", "aborted")
PROBE_SCALES = ("1-7", "0-100")
RESPONDENTS = ("human", "model")
PARTICIPANT_CODE_PATTERN = r"^[A-Za-z0-9_-]{2,32}$"


def utcnow() -> datetime:
    """The current time as a tz-aware UTC datetime (the only clock rows use)."""
    return datetime.now(UTC)


def _in(column: str, values: tuple[str, ...]) -> str:
    quoted = ", ".join(f"'{v}'" for v in values)
    return f"{column} IN ({quoted})"


class Base(DeclarativeBase):
    """Declarative base carrying the naming convention and the JSON type map."""

    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {dict[str, Any]: JSONType, list[Any]: JSONType}


class Participant(Base):
    """A pseudonymous participant (human) or a model configuration's identity."""

    __tablename__ = "participant"
    __table_args__ = (CheckConstraint(_in("kind", PARTICIPANT_KINDS), name="kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    code: Mapped[str] = mapped_column(String(32), unique=True)
    kind: Mapped[str] = mapped_column(String(8))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Session(Base):
    """One sitting of a participant, or one batch of model simulations, with provenance."""

    __tablename__ = "session"
    __table_args__ = (
        CheckConstraint(_in("mode", SESSION_MODES), name="mode"),
        CheckConstraint(_in("status", SESSION_STATUSES), name="status"),
        Index(None, "participant_id", "started_at"),
        Index(None, "status"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    uuid: Mapped[str] = mapped_column(String(36), unique=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participant.id", ondelete="CASCADE"))
    mode: Mapped[str] = mapped_column(String(8))
    status: Mapped[str] = mapped_column(String(12), default="running")
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    station: Mapped[str | None] = mapped_column(String(64))
    pid: Mapped[int | None] = mapped_column(Integer)
    software_version: Mapped[str] = mapped_column(String(32))
    git_commit: Mapped[str | None] = mapped_column(String(40))
    config_hash: Mapped[str] = mapped_column(String(64))
    config: Mapped[dict[str, Any] | None]
    master_seed: Mapped[int] = mapped_column(BigInteger)
    counterbalancing_cell: Mapped[int | None] = mapped_column(Integer)
    level_order: Mapped[list[Any]]
    display_width: Mapped[int | None] = mapped_column(Integer)
    display_height: Mapped[int | None] = mapped_column(Integer)
    refresh_hz: Mapped[float | None] = mapped_column(Float)
    display: Mapped[dict[str, Any] | None]
    model_params: Mapped[dict[str, Any] | None]
    summaries_only: Mapped[bool] = mapped_column(Boolean, default=False)
    #: SHA-256 over the session's runs (with their frame checksums), events and probe
    #: answers, stored when the session ends (:mod:`data.integrity`).
    digest: Mapped[str | None] = mapped_column(String(64))


class Run(Base):
    """One attempt at one level; a resumed level is a new attempt with the same order."""

    __tablename__ = "run"
    __table_args__ = (
        CheckConstraint(_in("status", RUN_STATUSES), name="status"),
        CheckConstraint('"order" >= 0 AND attempt >= 0', name="order_nonneg"),
        UniqueConstraint("session_id", "order", "attempt"),
        Index(None, "level_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("session.id", ondelete="CASCADE"))
    level_id: Mapped[str] = mapped_column(String(64))
    level_hash: Mapped[str] = mapped_column(String(64))
    seed: Mapped[int] = mapped_column(BigInteger)
    order: Mapped[int] = mapped_column(Integer)
    attempt: Mapped[int] = mapped_column(Integer, default=0)
    status: Mapped[str] = mapped_column(String(12), default="running")
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    summary: Mapped[dict[str, Any] | None]
    #: Frames the recorder was given, and their checksum (:mod:`data.columns`), stored
    #: by ``end_run``: replay and ``db verify`` detect missing or altered frames by them.
    n_frames: Mapped[int | None] = mapped_column(Integer)
    frames_checksum: Mapped[str | None] = mapped_column(String(64))


class Frame(Base):
    """The engine state of one ship at one tick (docs/design.md §1, §6)."""

    __tablename__ = "frame"
    __table_args__ = (CheckConstraint('"input" IN (-1, 0, 1)', name="input"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"), primary_key=True)
    tick: Mapped[int] = mapped_column(Integer, primary_key=True)
    t: Mapped[float] = mapped_column(Float)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    input: Mapped[int] = mapped_column(SmallInteger)
    drift: Mapped[float] = mapped_column(Float)
    crash: Mapped[bool] = mapped_column(Boolean)
    suspended: Mapped[bool] = mapped_column(Boolean)


class ModelFrame(Base):
    """A model's internals at one tick (docs/design.md §4.5); NaN is stored as NULL."""

    __tablename__ = "model_frame"

    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"), primary_key=True)
    tick: Mapped[int] = mapped_column(Integer, primary_key=True)
    ll_soc: Mapped[float | None] = mapped_column(Float)
    hl_soc: Mapped[float | None] = mapped_column(Float)
    k: Mapped[float | None] = mapped_column(Float)
    f: Mapped[float | None] = mapped_column(Float)
    pi: Mapped[float | None] = mapped_column(Float)
    drift_estimate: Mapped[float | None] = mapped_column(Float)
    goal_x: Mapped[float | None] = mapped_column(Float)
    strategy: Mapped[str | None] = mapped_column(String(16))
    field_size: Mapped[int | None] = mapped_column(Integer)


class Event(Base):
    """A discrete happening: key down/up, crash, probe shown, pause, dropped frame…

    ``session_id`` is always set; ``run_id`` is NULL for session-level events
    (for example a pause between levels or a resume).
    """

    __tablename__ = "event"
    __table_args__ = (
        ForeignKeyConstraint(["session_id"], ["session.id"], ondelete="CASCADE"),
        ForeignKeyConstraint(["run_id"], ["run.id"], ondelete="CASCADE"),
        Index(None, "run_id", "tick"),
        Index(None, "session_id"),
        Index(None, "kind"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True, autoincrement=True)
    session_id: Mapped[int] = mapped_column(Integer)
    run_id: Mapped[int | None] = mapped_column(Integer)
    tick: Mapped[int | None] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(32))
    t_ns: Mapped[int | None] = mapped_column(BigInteger)
    payload: Mapped[dict[str, Any] | None]


class ProbeResponse(Base):
    """An answer to a SoC probe, by a participant or by the model (docs/design.md §4.6, §5)."""

    __tablename__ = "probe_response"
    __table_args__ = (
        CheckConstraint(_in("scale", PROBE_SCALES), name="scale"),
        CheckConstraint(_in("respondent", RESPONDENTS), name="respondent"),
        Index(None, "run_id", "tick"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"))
    tick: Mapped[int] = mapped_column(Integer)
    probe: Mapped[str] = mapped_column(String(64))
    question: Mapped[str] = mapped_column(Text)
    scale: Mapped[str] = mapped_column(String(8))
    rating: Mapped[float] = mapped_column(Float)
    rt_ms: Mapped[float | None] = mapped_column(Float)
    respondent: Mapped[str] = mapped_column(String(8))
    ll_soc: Mapped[float | None] = mapped_column(Float)
    hl_soc: Mapped[float | None] = mapped_column(Float)
    marker_path: Mapped[list[Any] | None]
    t_ns: Mapped[int | None] = mapped_column(BigInteger)


class Fit(Base):
    """A per-participant model fit (docs/design.md §7) with its provenance."""

    __tablename__ = "fit"
    __table_args__ = (Index(None, "participant_id", "model_variant"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participant.id", ondelete="CASCADE"))
    model_variant: Mapped[str] = mapped_column(String(32))
    method: Mapped[str] = mapped_column(String(64))
    params: Mapped[dict[str, Any]]
    uncertainty: Mapped[dict[str, Any] | None]
    objective: Mapped[float | None] = mapped_column(Float)
    loglik: Mapped[float | None] = mapped_column(Float)
    aic: Mapped[float | None] = mapped_column(Float)
    bic: Mapped[float | None] = mapped_column(Float)
    n_simulations: Mapped[int | None] = mapped_column(Integer)
    run_ids: Mapped[list[Any] | None]
    config_hash: Mapped[str | None] = mapped_column(String(64))
    software_version: Mapped[str] = mapped_column(String(32))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


#: Tables in dependency order (parents first), as export writes them.
TABLES = (
    "participant",
    "session",
    "run",
    "frame",
    "model_frame",
    "event",
    "probe_response",
    "fit",
)
