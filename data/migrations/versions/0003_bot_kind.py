"""Participant kind ``bot``: the app's scripted player is kept apart from people.

Revision ID: 0003
Revises: 0002
Create Date: 2025-01-20

Before this revision ``play --agent bot`` stored its sessions under participant
kind ``human``. Such participants are told apart by their sessions' config, which
has always recorded the agent (``session.config["agent"]``): a ``human``
participant whose every session says ``"agent": "bot"`` becomes ``bot``. A code
that has both keyboard and bot sessions stays ``human`` (one participant has one
kind; such a mix should not exist, and a person's data is not hidden on a guess).
Downgrading turns ``bot`` back into ``human``, as the old schema had no other place.

On SQLite the CHECK constraint can only change by rebuilding the table;
data/migrate.py switches foreign keys off around the migration transaction for
that (SQLite's documented procedure), so the rebuild cascades nothing.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

NEW = "kind IN ('human', 'bot', 'model')"
OLD = "kind IN ('human', 'model')"


def _set_check(condition: str) -> None:
    with op.batch_alter_table("participant", recreate="auto") as batch:
        batch.drop_constraint(op.f("ck_participant_kind"), type_="check")
        batch.create_check_constraint(op.f("ck_participant_kind"), condition)
    if op.get_bind().dialect.name == "sqlite":
        bad = op.get_bind().exec_driver_sql("PRAGMA foreign_key_check").fetchall()
        if bad:  # pragma: no cover - the rebuild keeps ids, so nothing can dangle
            raise RuntimeError(f"participant rebuild left dangling references: {bad[:5]}")


def upgrade() -> None:
    """Allow kind 'bot' and move old bot-only participants to it."""
    _set_check(NEW)
    conn = op.get_bind()
    participant = sa.table(
        "participant", sa.column("id", sa.Integer()), sa.column("kind", sa.String())
    )
    session = sa.table(
        "session", sa.column("participant_id", sa.Integer()), sa.column("config", sa.JSON())
    )
    agents: dict[int, set[str]] = {}
    rows = conn.execute(
        sa.select(session.c.participant_id, session.c.config)
        .select_from(session.join(participant, participant.c.id == session.c.participant_id))
        .where(participant.c.kind == "human")
    )
    for pid, config in rows:
        agent = config.get("agent") if isinstance(config, dict) else None
        agents.setdefault(pid, set()).add(str(agent) if agent is not None else "keyboard")
    bots = [pid for pid, seen in agents.items() if seen == {"bot"}]
    if bots:
        conn.execute(participant.update().where(participant.c.id.in_(bots)).values(kind="bot"))


def downgrade() -> None:
    """Bots become 'human' again and the old CHECK returns."""
    participant = sa.table("participant", sa.column("kind", sa.String()))
    op.get_bind().execute(
        participant.update().where(participant.c.kind == "bot").values(kind="human")
    )
    _set_check(OLD)
