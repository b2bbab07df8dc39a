"""Schema and migrations, on SQLite and on a real PostgreSQL server."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from soclab.data import migrate
from soclab.data.db import make_engine, parse_url
from soclab.data.schema import TABLES, Base, Frame, Participant, Run, Session
from sqlalchemy import insert, inspect, text
from sqlalchemy.exc import IntegrityError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def engine(db_url):
    eng = make_engine(parse_url(db_url))
    migrate.prepare_target(parse_url(db_url))
    yield eng
    eng.dispose()


def _tables(engine) -> set[str]:
    with engine.connect() as conn:
        return set(inspect(conn).get_table_names())


def test_upgrade_builds_exactly_the_orm_schema(engine):
    before, after = migrate.upgrade(engine)
    assert before is None and after == migrate.head_revision()
    assert set(TABLES) <= _tables(engine)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == [], f"schema.py and the migrations disagree: {diff}"


def test_downgrade_upgrade_round_trip(engine):
    migrate.upgrade(engine)
    before, after = migrate.downgrade(engine, "base")
    assert before == migrate.head_revision() and after is None
    assert not (set(TABLES) & _tables(engine))
    migrate.upgrade(engine)
    assert set(TABLES) <= _tables(engine)


def test_upgrade_twice_is_a_no_op(engine):
    migrate.upgrade(engine)
    before, after = migrate.upgrade(engine)
    assert before == after == migrate.head_revision()


@pytest.mark.slow
def test_alembic_command_line_round_trip(db_url, tmp_path):
    """`alembic -c data/alembic.ini` works from any directory, up and down."""
    env = {**os.environ, "SOCLAB_DB": ""}
    alembic = [sys.executable, "-m", "alembic", "-c", str(REPO / "data" / "alembic.ini")]

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        res = subprocess.run(
            [*alembic, "-x", f"db={db_url}", *args],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert res.returncode == 0, res.stderr
        return res

    eng = make_engine(parse_url(db_url))
    try:
        run("upgrade", "head")
        assert set(TABLES) <= _tables(eng)
        assert migrate.head_revision() in run("current").stdout
        run("downgrade", "base")
        assert not (set(TABLES) & _tables(eng))
        run("upgrade", "head")
        assert set(TABLES) <= _tables(eng)
    finally:
        eng.dispose()


def _session_row(pid: int) -> dict:
    return dict(
        uuid=os.urandom(8).hex(),
        participant_id=pid,
        mode="run",
        status="running",
        software_version="t",
        config_hash="0" * 64,
        master_seed=1,
        level_order=["a"],
        summaries_only=False,
    )


def test_constraints_guard_the_data(engine):
    migrate.upgrade(engine)
    with engine.begin() as conn:
        pid = conn.execute(
            insert(Participant).values(code="P1", kind="human").returning(Participant.id)
        ).scalar_one()
        sid = conn.execute(
            insert(Session).values(**_session_row(pid)).returning(Session.id)
        ).scalar_one()
        rid = conn.execute(
            insert(Run)
            .values(session_id=sid, level_id="a", level_hash="h", seed=1, order=0)
            .returning(Run.id)
        ).scalar_one()
        frame = dict(
            run_id=rid,
            tick=0,
            t=0.0,
            x=1.0,
            y=2.0,
            input=0,
            drift=0.0,
            crash=False,
            suspended=False,
        )
        conn.execute(insert(Frame).values(**frame))

    bad = [
        (Frame, {**frame}),  # duplicate (run_id, tick)
        (Frame, {**frame, "tick": 1, "input": 2}),  # input outside -1/0/1
        (Frame, {**frame, "tick": 2, "run_id": rid + 99}),  # no such run
        (Participant, {"code": "P1", "kind": "human"}),  # duplicate code
        (Participant, {"code": "P2", "kind": "robot"}),  # unknown kind
        (Run, {"session_id": sid, "level_id": "a", "level_hash": "h", "seed": 1, "order": 0}),
        (Session, {**_session_row(pid), "mode": "party"}),
    ]
    for model, values in bad:
        with pytest.raises(IntegrityError):
            with engine.begin() as conn:
                conn.execute(insert(model).values(**values))


def test_deleting_a_run_deletes_its_frames(engine):
    migrate.upgrade(engine)
    with engine.begin() as conn:
        pid = conn.execute(
            insert(Participant).values(code="P1", kind="human").returning(Participant.id)
        ).scalar_one()
        sid = conn.execute(
            insert(Session).values(**_session_row(pid)).returning(Session.id)
        ).scalar_one()
        rid = conn.execute(
            insert(Run)
            .values(session_id=sid, level_id="a", level_hash="h", seed=1, order=0)
            .returning(Run.id)
        ).scalar_one()
        conn.execute(
            insert(Frame),
            [
                dict(
                    run_id=rid,
                    tick=i,
                    t=0.0,
                    x=1.0,
                    y=2.0,
                    input=0,
                    drift=0.0,
                    crash=False,
                    suspended=False,
                )
                for i in range(3)
            ],
        )
    with engine.begin() as conn:
        conn.execute(text("DELETE FROM run"))
        assert conn.execute(text("SELECT count(*) FROM frame")).scalar_one() == 0


def test_integrity_and_bot_kind_migrations_keep_every_row(engine):
    """0001 -> head on a database with data: old bot sessions become kind bot, nothing lost."""
    from datetime import UTC, datetime

    migrate.upgrade(engine, "0001")
    now = datetime.now(UTC)

    def session(conn, pid: int, agent: str | None) -> int:
        config = {} if agent is None else {"agent": agent}
        return conn.execute(
            text(
                "INSERT INTO session (uuid, participant_id, mode, status, started_at, "
                "software_version, config_hash, config, master_seed, level_order, summaries_only) "
                "VALUES (:u, :p, 'run', 'completed', :t, '0', 'h', :c, 1, '[]', false) RETURNING id"
            ),
            {"u": f"u{pid}{agent}", "p": pid, "t": now, "c": json.dumps(config)},
        ).scalar_one()

    with engine.begin() as conn:
        ids = {}
        for code in ("BOT1", "P001", "MIX1"):
            ids[code] = conn.execute(
                text(
                    "INSERT INTO participant (code, kind, created_at) "
                    "VALUES (:c, 'human', :t) RETURNING id"
                ),
                {"c": code, "t": now},
            ).scalar_one()
        bot_sid = session(conn, ids["BOT1"], "bot")
        session(conn, ids["P001"], "keyboard")
        session(conn, ids["MIX1"], "bot")
        session(conn, ids["MIX1"], None)
        rid = conn.execute(
            text(
                'INSERT INTO run (session_id, level_id, level_hash, seed, "order", attempt, '
                "status, started_at, summary) VALUES (:s, 'a', 'h', 1, 0, 0, 'completed', :t, "
                ":m) RETURNING id"
            ),
            {"s": bot_sid, "t": now, "m": json.dumps({"n_frames": 3})},
        ).scalar_one()
        for tick in (1, 2, 3):
            conn.execute(
                text("INSERT INTO frame VALUES (:r, :k, 0.0, 1.0, 2.0, 0, 0.0, false, false)"),
                {"r": rid, "k": tick},
            )
    migrate.upgrade(engine)
    with engine.begin() as conn:
        kinds = dict(conn.execute(text("SELECT code, kind FROM participant")).all())
        assert kinds == {"BOT1": "bot", "P001": "human", "MIX1": "human"}
        assert conn.execute(text("SELECT count(*) FROM session")).scalar_one() == 4
        assert conn.execute(text("SELECT count(*) FROM frame")).scalar_one() == 3
        assert conn.execute(text("SELECT n_frames FROM run")).scalar_one() == 3
        conn.execute(
            insert(Participant).values(code="BOT2", kind="bot", created_at=now)
        )  # the new CHECK allows it
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(insert(Participant).values(code="X001", kind="robot", created_at=now))
    migrate.downgrade(engine, "0001")
    with engine.begin() as conn:
        kinds = dict(conn.execute(text("SELECT code, kind FROM participant")).all())
        assert set(kinds.values()) == {"human"} and len(kinds) == 4
        assert conn.execute(text("SELECT count(*) FROM frame")).scalar_one() == 3
        cols = {c["name"] for c in inspect(conn).get_columns("run")}
        assert "n_frames" not in cols
