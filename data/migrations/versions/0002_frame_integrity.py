"""Replay integrity: run.n_frames and run.frames_checksum, session.digest.

Revision ID: 0002
Revises: 0001
Create Date: 2025-01-20

``end_run`` stores how many frames the recorder was given and their checksum
(``soclab-frames-v2``, see data/columns.py), and ``end_session`` a digest of the
session's runs, events and probe answers (data/integrity.py), so that replay and
``soclab db verify`` notice frames missing at the end of a run and altered values.

Runs recorded before this revision get ``n_frames`` from ``summary.n_frames``, which
the recorder has always stored; their checksum stays NULL (hashing the frames now
would bless whatever the database holds today).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSON_TYPE = sa.JSON()


def upgrade() -> None:
    """Add the columns and backfill n_frames from the run summaries."""
    op.add_column("run", sa.Column("n_frames", sa.Integer(), nullable=True))
    op.add_column("run", sa.Column("frames_checksum", sa.String(length=64), nullable=True))
    op.add_column("session", sa.Column("digest", sa.String(length=64), nullable=True))
    conn = op.get_bind()
    run = sa.table(
        "run",
        sa.column("id", sa.Integer()),
        sa.column("summary", JSON_TYPE),
        sa.column("n_frames", sa.Integer()),
    )
    updates = []
    for rid, summary in conn.execute(sa.select(run.c.id, run.c.summary)):
        n = summary.get("n_frames") if isinstance(summary, dict) else None
        if isinstance(n, int) and not isinstance(n, bool) and n >= 0:
            updates.append({"rid": rid, "n": n})
    if updates:
        conn.execute(
            run.update().where(run.c.id == sa.bindparam("rid")).values(n_frames=sa.bindparam("n")),
            updates,
        )


def downgrade() -> None:
    """Drop the columns again (the summaries keep n_frames)."""
    with op.batch_alter_table("session") as batch:
        batch.drop_column("digest")
    with op.batch_alter_table("run") as batch:
        batch.drop_column("frames_checksum")
        batch.drop_column("n_frames")
