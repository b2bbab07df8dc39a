"""Initial schema: participant, session, run, frame, model_frame, event, probe_response, fit.

Revision ID: 0001
Revises:
Create Date: 2024-12-14

Written out in full (not imported from data.schema) so that this revision keeps
building the same schema when data/schema.py moves on.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSON_TYPE = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")
BIG_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    """Upgrade schema."""
    op.create_table(
        "participant",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("code", sa.String(length=32), nullable=False),
        sa.Column("kind", sa.String(length=8), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint("kind IN ('human', 'model')", name=op.f("ck_participant_kind")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_participant")),
        sa.UniqueConstraint("code", name=op.f("uq_participant_code")),
    )
    op.create_table(
        "fit",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("model_variant", sa.String(length=32), nullable=False),
        sa.Column("method", sa.String(length=64), nullable=False),
        sa.Column("params", JSON_TYPE, nullable=False),
        sa.Column("uncertainty", JSON_TYPE, nullable=True),
        sa.Column("objective", sa.Float(), nullable=True),
        sa.Column("loglik", sa.Float(), nullable=True),
        sa.Column("aic", sa.Float(), nullable=True),
        sa.Column("bic", sa.Float(), nullable=True),
        sa.Column("n_simulations", sa.Integer(), nullable=True),
        sa.Column("run_ids", JSON_TYPE, nullable=True),
        sa.Column("config_hash", sa.String(length=64), nullable=True),
        sa.Column("software_version", sa.String(length=32), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["participant_id"],
            ["participant.id"],
            name=op.f("fk_fit_participant_id_participant"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_fit")),
    )
    op.create_index(
        op.f("ix_fit_participant_id_model_variant"),
        "fit",
        ["participant_id", "model_variant"],
        unique=False,
    )
    op.create_table(
        "session",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("uuid", sa.String(length=36), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("mode", sa.String(length=8), nullable=False),
        sa.Column("status", sa.String(length=12), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("station", sa.String(length=64), nullable=True),
        sa.Column("pid", sa.Integer(), nullable=True),
        sa.Column("software_version", sa.String(length=32), nullable=False),
        sa.Column("git_commit", sa.String(length=40), nullable=True),
        sa.Column("config_hash", sa.String(length=64), nullable=False),
        sa.Column("config", JSON_TYPE, nullable=True),
        sa.Column("master_seed", sa.BigInteger(), nullable=False),
        sa.Column("counterbalancing_cell", sa.Integer(), nullable=True),
        sa.Column("level_order", JSON_TYPE, nullable=False),
        sa.Column("display_width", sa.Integer(), nullable=True),
        sa.Column("display_height", sa.Integer(), nullable=True),
        sa.Column("refresh_hz", sa.Float(), nullable=True),
        sa.Column("display", JSON_TYPE, nullable=True),
        sa.Column("model_params", JSON_TYPE, nullable=True),
        sa.Column("summaries_only", sa.Boolean(), nullable=False),
        sa.CheckConstraint("mode IN ('pilot', 'run', 'sim')", name=op.f("ck_session_mode")),
        sa.CheckConstraint(
            "status IN ('running', 'completed', 'aborted')", name=op.f("ck_session_status")
        ),
        sa.ForeignKeyConstraint(
            ["participant_id"],
            ["participant.id"],
            name=op.f("fk_session_participant_id_participant"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_session")),
        sa.UniqueConstraint("uuid", name=op.f("uq_session_uuid")),
    )
    op.create_index(
        op.f("ix_session_participant_id_started_at"),
        "session",
        ["participant_id", "started_at"],
        unique=False,
    )
    op.create_index(op.f("ix_session_status"), "session", ["status"], unique=False)
    op.create_table(
        "run",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("level_id", sa.String(length=64), nullable=False),
        sa.Column("level_hash", sa.String(length=64), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("order", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=12), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("summary", JSON_TYPE, nullable=True),
        sa.CheckConstraint(
            "status IN ('running', 'completed', 'aborted')", name=op.f("ck_run_status")
        ),
        sa.CheckConstraint('"order" >= 0 AND attempt >= 0', name=op.f("ck_run_order_nonneg")),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["session.id"],
            name=op.f("fk_run_session_id_session"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_run")),
        sa.UniqueConstraint(
            "session_id", "order", "attempt", name=op.f("uq_run_session_id_order_attempt")
        ),
    )
    op.create_index(op.f("ix_run_level_id"), "run", ["level_id"], unique=False)
    op.create_table(
        "event",
        sa.Column("id", BIG_ID, autoincrement=True, nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.Column("tick", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("t_ns", sa.BigInteger(), nullable=True),
        sa.Column("payload", JSON_TYPE, nullable=True),
        sa.ForeignKeyConstraint(
            ["run_id"], ["run.id"], name=op.f("fk_event_run_id_run"), ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["session.id"],
            name=op.f("fk_event_session_id_session"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_event")),
    )
    op.create_index(op.f("ix_event_kind"), "event", ["kind"], unique=False)
    op.create_index(op.f("ix_event_run_id_tick"), "event", ["run_id", "tick"], unique=False)
    op.create_index(op.f("ix_event_session_id"), "event", ["session_id"], unique=False)
    op.create_table(
        "frame",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("tick", sa.Integer(), nullable=False),
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("x", sa.Float(), nullable=False),
        sa.Column("y", sa.Float(), nullable=False),
        sa.Column("input", sa.SmallInteger(), nullable=False),
        sa.Column("drift", sa.Float(), nullable=False),
        sa.Column("crash", sa.Boolean(), nullable=False),
        sa.Column("suspended", sa.Boolean(), nullable=False),
        sa.CheckConstraint('"input" IN (-1, 0, 1)', name=op.f("ck_frame_input")),
        sa.ForeignKeyConstraint(
            ["run_id"], ["run.id"], name=op.f("fk_frame_run_id_run"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("run_id", "tick", name=op.f("pk_frame")),
    )
    op.create_table(
        "model_frame",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("tick", sa.Integer(), nullable=False),
        sa.Column("ll_soc", sa.Float(), nullable=True),
        sa.Column("hl_soc", sa.Float(), nullable=True),
        sa.Column("k", sa.Float(), nullable=True),
        sa.Column("f", sa.Float(), nullable=True),
        sa.Column("pi", sa.Float(), nullable=True),
        sa.Column("drift_estimate", sa.Float(), nullable=True),
        sa.Column("goal_x", sa.Float(), nullable=True),
        sa.Column("strategy", sa.String(length=16), nullable=True),
        sa.Column("field_size", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["run_id"], ["run.id"], name=op.f("fk_model_frame_run_id_run"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("run_id", "tick", name=op.f("pk_model_frame")),
    )
    op.create_table(
        "probe_response",
        sa.Column("id", BIG_ID, autoincrement=True, nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("tick", sa.Integer(), nullable=False),
        sa.Column("probe", sa.String(length=64), nullable=False),
        sa.Column("question", sa.Text(), nullable=False),
        sa.Column("scale", sa.String(length=8), nullable=False),
        sa.Column("rating", sa.Float(), nullable=False),
        sa.Column("rt_ms", sa.Float(), nullable=True),
        sa.Column("respondent", sa.String(length=8), nullable=False),
        sa.Column("ll_soc", sa.Float(), nullable=True),
        sa.Column("hl_soc", sa.Float(), nullable=True),
        sa.Column("marker_path", JSON_TYPE, nullable=True),
        sa.Column("t_ns", sa.BigInteger(), nullable=True),
        sa.CheckConstraint(
            "respondent IN ('human', 'model')", name=op.f("ck_probe_response_respondent")
        ),
        sa.CheckConstraint("scale IN ('1-7', '0-100')", name=op.f("ck_probe_response_scale")),
        sa.ForeignKeyConstraint(
            ["run_id"], ["run.id"], name=op.f("fk_probe_response_run_id_run"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_probe_response")),
    )
    op.create_index(
        op.f("ix_probe_response_run_id_tick"), "probe_response", ["run_id", "tick"], unique=False
    )


def downgrade() -> None:
    """Downgrade schema."""
    op.drop_index(op.f("ix_probe_response_run_id_tick"), table_name="probe_response")
    op.drop_table("probe_response")
    op.drop_table("model_frame")
    op.drop_table("frame")
    op.drop_index(op.f("ix_event_session_id"), table_name="event")
    op.drop_index(op.f("ix_event_run_id_tick"), table_name="event")
    op.drop_index(op.f("ix_event_kind"), table_name="event")
    op.drop_table("event")
    op.drop_index(op.f("ix_run_level_id"), table_name="run")
    op.drop_table("run")
    op.drop_index(op.f("ix_session_status"), table_name="session")
    op.drop_index(op.f("ix_session_participant_id_started_at"), table_name="session")
    op.drop_table("session")
    op.drop_index(op.f("ix_fit_participant_id_model_variant"), table_name="fit")
    op.drop_table("fit")
    op.drop_table("participant")
