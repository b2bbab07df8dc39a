"""Tamper evidence: run counts and checksums, session digests, db verify, tampered values."""

from __future__ import annotations

import json

import numpy as np
from soclab.cli.main import main
from soclab.data import read
from soclab.data.columns import FRAME_DATA_COLUMNS, FrameDigest, frames_checksum
from soclab.data.db import make_engine, parse_url
from soclab.data.recorder import Recorder
from sqlalchemy import text

from tests.cliout import problem_text


def _session(db: str, n: int = 300) -> tuple[int, int]:
    with Recorder(db) as rec:
        sid = rec.start_session("P001", "human", "run", 1, level_order=["a"])
        rid = rec.start_run(sid, "a", "h", 1, 0)
        for t in range(1, n + 1):  # one tick at a time, as the app records
            rec.record_frames(
                rid,
                tick=t,
                t=t / 60,
                x=400.0 - t,
                y=3.0 * t,
                input=t % 3 - 1,
                drift=-0.0,
                crash=t == 50,
            )
        rec.record_event(rid, 50, "crash", payload={"x": 1.5})
        rec.record_probe(rid, tick=100, probe="p1", question="q", scale="1-7", rating=4)
        rec.end_run(rid, summary={"crashes": 1})
        rec.end_session(sid)
    return sid, rid


def _sql(db: str, stmt: str) -> None:
    read.dispose()
    engine = make_engine(parse_url(db))
    with engine.begin() as conn:
        conn.execute(text(stmt))
    engine.dispose()


def test_streamed_checksum_equals_the_whole_array_checksum():
    rng = np.random.Generator(np.random.PCG64(3))
    cols = {
        "tick": np.arange(1, 101),
        "t": rng.random(100),
        "x": rng.random(100),
        "y": rng.random(100),
        "input": rng.integers(-1, 2, 100),
        "drift": np.zeros(100),
        "crash": rng.random(100) < 0.1,
        "suspended": np.zeros(100, bool),
    }
    d = FrameDigest()
    for i in range(60):  # single rows, then a batch: the order of arrival does not matter
        d.add_row([cols[n][i] for n in FRAME_DATA_COLUMNS])
    d.add_columns({n: v[60:] for n, v in cols.items()})
    assert d.n == 100 and d.hexdigest() == frames_checksum(cols)
    cols["x"] = cols["x"].copy()
    cols["x"][7] = np.nextafter(cols["x"][7], 2)  # one ulp
    assert frames_checksum(cols) != d.hexdigest()


def test_end_run_stores_count_and_checksum(db_url):
    sid, rid = _session(db_url)
    run = read.runs(db_url).iloc[0]
    assert run["n_frames"] == 300
    fr = read.frames(rid, db_url)
    assert run["frames_checksum"] == frames_checksum(
        {n: fr[n].to_numpy() for n in FRAME_DATA_COLUMNS}
    )
    assert read.sessions(db_url).iloc[0]["digest"]


def test_db_verify_intact_then_names_each_tampering(db_url, capsys):
    sid, rid = _session(db_url)
    assert main(["--db", db_url, "db", "verify", str(sid)]) == 0
    assert "intact" in capsys.readouterr().out
    _sql(db_url, "UPDATE probe_response SET rating = 6")
    assert main(["--db", db_url, "db", "verify", str(sid)]) == 1
    err = capsys.readouterr().err
    assert "runs, events or probe answers differ" in err and problem_text(err).count("\n") == 1
    _sql(db_url, f"DELETE FROM frame WHERE run_id = {rid} AND tick > 200")
    assert main(["--db", db_url, "db", "verify", str(sid), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert not doc["ok"] and any(
        "100 of its 300 recorded frames are missing" in p for p in doc["problems"]
    )
    assert main(["--db", db_url, "db", "check"]) == 1
    assert "300 recorded" in capsys.readouterr().err
    assert main(["--db", db_url, "db", "verify", "999"]) == 2
    assert "session 999 does not exist" in capsys.readouterr().err


def test_an_event_edited_afterwards_breaks_the_digest(db_url, capsys):
    sid, _ = _session(db_url)
    _sql(db_url, "UPDATE event SET tick = 51 WHERE kind = 'crash'")
    assert main(["--db", db_url, "db", "verify", str(sid)]) == 1


def test_tampered_values_give_one_line_not_a_traceback(sqlite_url, capsys, tmp_path):
    sid, rid = _session(sqlite_url)
    _sql(sqlite_url, "UPDATE frame SET x = 'abc' WHERE tick = 17")
    for cmd in (
        ["replay", str(rid)],
        ["db", "export", "--out", str(tmp_path / "export")],
    ):
        code = main(["--db", sqlite_url, *cmd])
        err = capsys.readouterr().err
        assert code == 2 and problem_text(err).count("\n") == 1 and "Traceback" not in err, (
            cmd,
            err,
        )
    assert "abc" in err
    assert main(["--db", sqlite_url, "db", "verify", str(sid)]) == 1  # the checksum catches it
    capsys.readouterr()
    _sql(sqlite_url, "UPDATE run SET seed = 'xyz'")
    assert main(["--db", sqlite_url, "report", "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert "column seed holds 'xyz'" in err and problem_text(err).count("\n") == 1
    _sql(sqlite_url, "UPDATE run SET seed = 1")
    _sql(sqlite_url, "UPDATE frame SET x = 1.0 WHERE tick = 17")
    _sql(sqlite_url, "UPDATE session SET config = '{not json'")
    for cmd in (
        ["replay", str(rid)],
        ["db", "verify", str(sid)],
        ["report", "--out", str(tmp_path)],
    ):
        code = main(["--db", sqlite_url, *cmd])
        err = capsys.readouterr().err
        assert code in (1, 2) and problem_text(err).count("\n") == 1 and "Traceback" not in err, (
            cmd,
            err,
        )
    _sql(sqlite_url, 'UPDATE session SET config = \'{"level_files": {"a": "[[[ no toml"}}\'')
    assert main(["--db", sqlite_url, "replay", str(rid)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    read.dispose()


def test_db_sessions_and_runs_list_tables_and_json(db_url, capsys):
    sid, rid = _session(db_url)
    assert main(["--db", db_url, "db", "sessions"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:5] == ["session", "participant", "kind", "mode", "status"]
    assert out[1].split()[:5] == [str(sid), "P001", "human", "run", "completed"]
    assert main(["--db", db_url, "db", "runs", "--participant", "P001", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["run"], r["frames"], r["recorded"], r["status"]) for r in rows] == [
        (rid, 300, 300, "completed")
    ]
    assert main(["--db", db_url, "db", "runs", "--participant", "NOBODY"]) == 2
    assert main(["--db", db_url, "db", "runs", "--participant", "bad code!"]) == 2
