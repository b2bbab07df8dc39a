"""The writer thread under failure: lost connections are survived, fatal errors surface."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from soclab.data import read
from soclab.data.db import make_engine, parse_url
from soclab.data.recorder import Recorder, RecordingError
from sqlalchemy import create_engine, text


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


def test_a_fatal_write_error_surfaces_on_the_next_call(db_url, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # close() writes a rescue file here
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
    with pytest.raises(RecordingError, match="recording failed"):
        deadline = time.monotonic() + 5
        tick = 20
        while time.monotonic() < deadline:
            rec.record_model_frames(rid, tick=tick, ll_soc=0.0)
            tick += 1
            time.sleep(0.05)
    with pytest.raises(RecordingError, match="saved to"):
        rec.close()
    assert len(list((tmp_path / "soclab-rescue").glob("rescue-*.json"))) == 1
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
    assert path.startswith(str(tmp_path / "soclab-rescue"))

    Base.metadata.tables["frame"].create(engine)  # the administrator repairs the database
    engine.dispose()
    assert restore(path, sqlite_url) == {
        "frame": 49,
        "model_frame": 0,
        "event": 1,
        "probe_response": 0,
    }
    frames = read.frames(rid, sqlite_url)
    assert frames["tick"].tolist() == list(range(1, 50)) and (frames["drift"] == 2.0).all()
    assert read.events(rid, sqlite_url)["payload"].tolist() == [{"obstacle": 2}]
