"""The writer thread under failure: lost connections are survived, fatal errors surface."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from soclab.data import read
from soclab.data.db import make_engine, parse_url
from soclab.data.faults import RecordingError
from soclab.data.recorder import Recorder
from sqlalchemy import create_engine, text

from tests.cliout import problem_text


@pytest.mark.postgres
@pytest.mark.slow
def test_killed_server_connections_lose_no_rows(pg_url):
    """An administrator (or a network blip) kills our connections again and again."""
    name = parse_url(pg_url).database
    admin = create_engine(parse_url(pg_url), isolation_level="AUTOCOMMIT")
    stop = threading.Event()
    kills = [0]

    def terminator() -> None:
        with admin.connect() as conn:
            while not stop.is_set():
                kills[0] += conn.execute(
                    text(
                        "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                        "WHERE datname = :d AND pid <> pg_backend_pid()"
                    ),
                    {"d": name},
                ).scalar_one()
                time.sleep(0.15)

    rec = Recorder(pg_url, heartbeat_interval=0.2)
    sid = rec.start_session("P001", "human", "run", 1, level_order=["a"])
    rid = rec.start_run(sid, "a", "h", 1, 0)
    killer = threading.Thread(target=terminator)
    killer.start()
    try:
        for tick in range(600):  # 2 s at 300 Hz
            rec.record_frames(rid, tick=tick, t=tick / 60, x=1.0, y=float(tick), input=0, drift=0.0)
            rec.record_event(rid, tick, "tick")
            time.sleep(1 / 300)
    finally:
        stop.set()
        killer.join()
    rec.end_run(rid)
    rec.end_session(sid)
    rec.close()
    admin.dispose()
    assert kills[0] > 0, "the test never killed a connection"
    assert read.frames(rid, pg_url)["tick"].tolist() == list(range(600))
    assert len(read.events(rid, pg_url)) == 600


def _rescue_dir(db_url: str, tmp_path):
    """Next to the SQLite file; for PostgreSQL, the working directory."""
    if db_url.startswith("sqlite"):
        return parse_url(db_url).database.rsplit("/", 1)[0] + "/soclab-rescue"
    return str(tmp_path / "soclab-rescue")


def test_a_fatal_write_error_surfaces_on_the_next_call(db_url, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # PostgreSQL: close() writes a rescue file here
    rec = Recorder(db_url)
    sid = rec.start_session("M1", "model", "sim", 1)
    rid = rec.start_run(sid, "a", "h", 1, 0)
    rec.record_model_frames(rid, tick=np.arange(10), ll_soc=np.zeros(10))
    rec.flush()
    engine = make_engine(parse_url(db_url))
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE model_frame"))
    engine.dispose()
    rec.record_model_frames(rid, tick=np.arange(10, 20), ll_soc=np.zeros(10))
    with pytest.raises(RecordingError, match="cannot store the recorded data"):
        deadline = time.monotonic() + 5
        tick = 20
        while time.monotonic() < deadline:
            rec.record_model_frames(rid, tick=tick, ll_soc=0.0)
            tick += 1
            time.sleep(0.05)
    rec.close()  # quietly: the fault already rescued everything and marked the session
    from pathlib import Path

    assert len(list(Path(_rescue_dir(db_url, tmp_path)).glob("rescue-*.json"))) == 1
    assert read.sessions(db_url)["status"].tolist() == ["aborted"]


def test_rows_that_cannot_be_written_are_rescued_and_restored(sqlite_url, tmp_path, monkeypatch):
    from soclab.data.rescue import restore
    from soclab.data.schema import Base

    monkeypatch.chdir(tmp_path)
    rec = Recorder(sqlite_url)
    sid = rec.start_session("P001", "human", "run", 1, level_order=["a"])
    rid = rec.start_run(sid, "a", "h", 1, 0)
    rec.record_frames(rid, tick=0, t=0.0, x=1.0, y=0.0, input=0, drift=0.0)
    rec.flush()
    engine = make_engine(parse_url(sqlite_url))
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE frame"))
    for tick in range(1, 50):
        rec.record_frames(rid, tick=tick, t=tick / 60, x=1.0, y=float(tick), input=1, drift=2.0)
    rec.record_event(rid, 3, "crash", payload={"obstacle": 2})
    with pytest.raises(RecordingError, match="saved to") as info:
        rec.close()
    path = str(info.value).split("saved to ")[1]
    assert path.startswith(str(tmp_path / "db" / "soclab-rescue"))  # next to the database

    Base.metadata.tables["frame"].create(engine)  # the administrator repairs the database
    engine.dispose()
    counts = restore(path, sqlite_url)
    assert {k: counts[k] for k in ("frame", "model_frame", "event", "probe_response")} == {
        "frame": 49,
        "model_frame": 0,
        "event": 1,
        "probe_response": 0,
    }
    assert restore(path, sqlite_url)["already_restored"]  # twice: no IntegrityError, no doubles
    assert len(read.events(rid, sqlite_url)) == 1
    frames = read.frames(rid, sqlite_url)
    assert frames["tick"].tolist() == list(range(1, 50)) and (frames["drift"] == 2.0).all()
    assert read.events(rid, sqlite_url)["payload"].tolist() == [{"obstacle": 2}]


def _app_like_run(rec: Recorder, n: int = 120) -> tuple[int, int]:
    sid = rec.start_session("P001", "human", "run", 1, level_order=["a", "b"])
    rid = rec.start_run(sid, "a", "h", 1, 0)
    for tick in range(1, n + 1):
        rec.record_frames(rid, tick=tick, t=tick / 60, x=1.0, y=float(tick), input=0, drift=0.0)
    rec.record_probe(rid, tick=60, probe="p1", question="q", scale="1-7", rating=3)
    return sid, rid


@pytest.mark.parametrize("fault", ["missing table", "disk full"])
def test_storage_fault_at_level_end_rescues_next_to_db_and_marks(sqlite_url, fault, monkeypatch):
    """The database cannot be written when the level ends: one line, a rescue file, marks."""
    from pathlib import Path

    from soclab.cli.main import main
    from soclab.data import faults, writer
    from soclab.data.faults import StorageFault
    from sqlalchemy.exc import OperationalError

    rec = Recorder(sqlite_url, end_flush_s=1.0)
    sid, rid = _app_like_run(rec)
    rec.flush()
    for tick in range(121, 181):
        rec.record_frames(rid, tick=tick, t=tick / 60, x=1.0, y=float(tick), input=0, drift=0.0)
    if fault == "missing table":
        engine = make_engine(parse_url(sqlite_url))
        with engine.begin() as conn:
            conn.execute(text("DROP TABLE probe_response"))
        engine.dispose()
    else:  # every bulk write fails as SQLite does on a full disk (transient, so retried)

        def full(*_a, **_k):
            raise OperationalError("INSERT", {}, Exception("database or disk is full"))

        monkeypatch.setattr(writer, "bulk_insert", full)
        # it stays full: the end's wait and the writer's grace (1 s and 2 s) can only
        # time out, and short ones give the same fault
        rec.end_flush_s = 0.3
        monkeypatch.setattr(faults, "FAULT_GRACE_S", 0.25)
    rec.record_probe(rid, tick=170, probe="p2", question="q", scale="1-7", rating=6)
    with pytest.raises(StorageFault) as info:
        rec.end_run(rid, status="completed", summary={"crashes": 0})
    msg = str(info.value)
    assert "\n" not in msg and f"cannot store run {rid}" in msg
    path = info.value.rescue_file
    assert (
        path is not None
        and path.parent == Path(parse_url(sqlite_url).database).parent / "soclab-rescue"
    )
    rec.close()  # quietly: everything is rescued already
    if fault == "missing table":
        assert "marked run" in msg and f"session {sid} aborted" in msg
        assert read.sessions(sqlite_url).iloc[0]["status"] == "aborted"
        ev = read.events(db=sqlite_url, session_id=sid)
        assert ev["kind"].tolist()[-1] == "storage_fault"
        assert ev["payload"].tolist()[-1]["rescue_file"] == str(path)
        engine = make_engine(parse_url(sqlite_url))
        from soclab.data.schema import Base

        Base.metadata.tables["probe_response"].create(engine)
        engine.dispose()
    read.dispose()
    monkeypatch.undo()
    for _ in range(2):  # idempotent: the second restore changes nothing
        assert main(["--db", sqlite_url, "db", "rescue", str(path)]) == 0
    run = read.runs(sqlite_url).iloc[0]
    assert run["status"] == "completed" and run["n_frames"] == 180
    assert read.frames(rid, sqlite_url)["tick"].tolist() == list(range(1, 181))
    probes = read.probes(rid, sqlite_url)
    assert sorted(probes["tick"].tolist()) == ([170] if fault == "missing table" else [60, 170])
    assert main(["--db", sqlite_url, "db", "verify", str(sid)]) in (0, 1)
    read.dispose()


def test_corrupt_sqlite_file_gives_one_line_and_exit_2_everywhere(sqlite_url, tmp_path, capsys):
    from soclab.cli.main import main

    with Recorder(sqlite_url) as rec:
        sid, rid = _app_like_run(rec, n=3000)
        rec.end_run(rid)
        rec.end_session(sid)
    read.dispose()
    path = parse_url(sqlite_url).database
    with open(path, "r+b") as fh:  # overwrite pages in the middle of the file with junk
        fh.seek(4096 * 3)
        fh.write(b"\xa5" * 4096 * 4)
    out = str(tmp_path / "o")
    commands = [
        ["replay", str(rid)],
        ["db", "export", "--out", out],
        ["report", "--out", out],
        ["db", "verify", str(sid)],
        ["db", "upgrade"],
        ["fit", "P001", "--no-record"],
    ]
    for cmd in commands:
        code = main(["--db", sqlite_url, *cmd])
        err = capsys.readouterr().err
        assert code == 2 and problem_text(err).count("\n") == 1 and "Traceback" not in err, (
            cmd,
            code,
            err,
        )
        read.dispose()
    for cmd in (["db", "sessions"], ["db", "runs"]):  # these may not touch a damaged page
        code = main(["--db", sqlite_url, *cmd])
        err = capsys.readouterr().err
        assert code in (0, 2) and "Traceback" not in err and problem_text(err).count("\n") <= 1
    assert main(["--db", sqlite_url, "db", "check"]) == 1
    assert "integrity check" in capsys.readouterr().err


def test_app_storage_fault_says_so_and_keeps_the_data(sqlite_url, tmp_path, monkeypatch, capsys):
    """play: the database stops accepting frames mid-level -> screen, one line, rescue file."""
    from soclab.cli.main import main
    from soclab.data import writer
    from sqlalchemy.exc import OperationalError

    from tests.test_app import write_levels

    levels = write_levels(tmp_path, 1, length=500)
    real = writer.bulk_insert
    calls = [0]

    def failing(conn, table, columns, rows):
        calls[0] += 1
        if calls[0] > 2:  # the table went away after the first writes
            raise OperationalError("INSERT", {}, Exception("no such table: frame"))
        return real(conn, table, columns, rows)

    monkeypatch.setattr(writer, "bulk_insert", failing)
    code = main(
        ["--db", sqlite_url, "play", "--participant", "P001", "--pilot", "--agent", "bot",
         "--levels", levels[0], "--no-practice", "--break-seconds", "0"]
    )  # fmt: skip
    err = capsys.readouterr().err
    monkeypatch.undo()
    assert code == 1 and problem_text(err).count("\n") == 1 and "Traceback" not in err
    assert "the participant's data is saved in" in err and "session 1 aborted" in err
    path = err.split("saved in ")[1].split(" (restore")[0]
    assert path.startswith(str(tmp_path / "db" / "soclab-rescue"))
    assert read.sessions(sqlite_url).iloc[0]["status"] == "aborted"
    read.dispose()
    assert main(["--db", sqlite_url, "db", "rescue", path]) == 0
    run = read.runs(sqlite_url).iloc[0]
    frames = read.frames(int(run["id"]), sqlite_url)
    assert len(frames) == run["n_frames"] > 0  # every recorded frame is back
    assert frames["tick"].tolist() == list(range(1, len(frames) + 1))
    read.dispose()
