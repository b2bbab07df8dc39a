"""Session lifecycle: a station killed mid-run loses at most 1 s, is detected, and resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from soclab.data import read
from soclab.data.recorder import Recorder

REPO = Path(__file__).resolve().parents[1]
LEVELS = ["a_cone_marked_light", "b_obstacles_left_center", "c_cone_stochastic"]

# A participant station: level 0 lasts 1 s, level 1 would last ~30 min; 60 Hz pacing.
STATION = r"""
import json, sys, time
from soclab.data.recorder import Recorder
a = json.loads(sys.argv[1])
rec = Recorder(a["url"], station=a["station"], heartbeat_interval=0.3)
sid = rec.start_session(a["code"], "human", "run", master_seed=5, counterbalancing_cell=2,
                        level_order=a["levels"], display={"width": 800, "height": 600, "refresh_hz": 60.0})
print("session", sid, flush=True)
for order, level in enumerate(a["levels"]):
    rid = rec.start_run(sid, level, "h" * 64, seed=1000 + order, order=order)
    n = 60 if order == 0 else 100_000
    due = time.perf_counter()
    for tick in range(n):
        rec.record_frames(rid, tick=tick, t=tick / 60, x=400.0 + order, y=3.0 * tick,
                          input=(tick // 20) % 3 - 1, drift=30.0, crash=False, suspended=False)
        print("tick", order, tick, flush=True)
        due += 1 / 60
        time.sleep(max(0.0, due - time.perf_counter()))
    rec.end_run(rid, summary={"crashes": 0})
    print("done", order, flush=True)
"""


def start_station(url: str, code: str, station: str, log: Path) -> subprocess.Popen[str]:
    args = json.dumps({"url": url, "code": code, "station": station, "levels": LEVELS})
    return subprocess.Popen(
        [sys.executable, "-c", STATION, args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=log.open("w"),
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def kill_during_level_1(proc: subprocess.Popen[str], after_ticks: int, log: Path) -> int:
    """SIGKILL the station once it is ``after_ticks`` into level 1; returns the last tick seen."""
    watchdog = threading.Timer(60, proc.kill)
    watchdog.start()
    last = -1
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            parts = line.split()
            if parts[:2] == ["tick", "1"]:
                last = int(parts[2])
                if last >= after_ticks:
                    os.kill(proc.pid, signal.SIGKILL)
                    break
    finally:
        watchdog.cancel()
    proc.wait(timeout=10)
    assert last >= after_ticks, f"station stopped early: {log.read_text()}"
    assert proc.returncode == -signal.SIGKILL
    return last


@pytest.mark.slow
def test_killed_station_loses_at_most_a_second_and_resumes(db_url, tmp_path):
    log = tmp_path / "station.log"
    proc = start_station(db_url, "P007", "station-1", log)
    last_tick = kill_during_level_1(proc, after_ticks=150, log=log)

    # The next start on the same station sees that the process is gone.
    with Recorder(db_url, station="station-1") as rec:
        sessions = read.sessions(db_url)
        assert sessions["status"].tolist() == ["aborted"]
        sid = int(sessions["id"].iloc[0])
        assert sid in rec.aborted_on_start
        runs = read.runs(db_url)
        assert runs[["order", "attempt", "status"]].values.tolist() == [
            [0, 0, "completed"],
            [1, 0, "aborted"],
        ]
        # every frame of the completed level, and level 1 up to at most 1 s before the kill
        first, second = (read.frames(int(r), db_url) for r in runs["id"])
        assert first["tick"].tolist() == list(range(60))
        ticks = second["tick"].tolist()
        assert ticks == list(range(len(ticks))), "frames must be contiguous"
        assert ticks[-1] >= last_tick - 60, f"lost more than 1 s: {ticks[-1]} vs {last_tick}"
        assert (second["x"] == 401.0).all() and (first["x"] == 400.0).all()

        info = rec.find_resumable("P007")
        assert info is not None and info.session_id == sid
        assert (info.next_order, info.next_level_id, info.completed_orders) == (1, LEVELS[1], [0])
        assert (info.counterbalancing_cell, info.level_order, info.master_seed) == (2, LEVELS, 5)
        assert info.seeds == {0: 1000, 1: 1001}

        rec.resume_session(sid)
        for order in range(info.next_order, len(LEVELS)):
            seed = info.seeds.get(order, 1000 + order)
            rid = rec.start_run(sid, info.level_order[order], "h" * 64, seed, order)
            rec.record_frames(rid, tick=0, t=0.0, x=0.0, y=0.0, input=0, drift=0.0)
            rec.end_run(rid)
        rec.end_session(sid)
        assert rec.find_resumable("P007") is None

    runs = read.runs(db_url)
    assert runs[["order", "attempt", "status", "seed"]].values.tolist() == [
        [0, 0, "completed", 1000],
        [1, 0, "aborted", 1001],
        [1, 1, "completed", 1001],
        [2, 0, "completed", 1002],
    ]
    assert read.sessions(db_url)["status"].tolist() == ["completed"]
    kinds = read.events(db=db_url, session_id=sid)["kind"].tolist()
    assert kinds == ["session_aborted", "session_resumed"]


def session_time(url: str, column: str) -> datetime:
    """A time column of the only session, as an aware UTC datetime (SQLite stores naive UTC)."""
    value = read.sessions(url)[column].iloc[0].to_pydatetime()
    return value if value.tzinfo else value.replace(tzinfo=UTC)


def station_clock(monkeypatch: pytest.MonkeyPatch, now: datetime) -> None:
    """The clock dead-session detection reads: fixed at ``now`` (a busy machine cannot race it)."""
    monkeypatch.setattr("soclab.data.lifecycle.utcnow", lambda: now)


@pytest.mark.slow
def test_other_station_detects_death_by_stale_heartbeat(db_url, tmp_path, monkeypatch):
    log = tmp_path / "station.log"
    proc = start_station(db_url, "P008", "station-A", log)
    kill_during_level_1(proc, after_ticks=10, log=log)
    beat = session_time(db_url, "heartbeat_at")  # the dead station's last heartbeat
    station_clock(monkeypatch, beat + timedelta(seconds=1.0))
    with Recorder(db_url, station="station-B", stale_after=1.5) as rec:
        # A different station cannot look at the process: it must wait for the heartbeat.
        assert rec.aborted_on_start == []
        assert read.sessions(db_url)["status"].tolist() == ["running"]
        assert rec.find_resumable("P008") is None
        station_clock(monkeypatch, beat + timedelta(seconds=1.7))
        info = rec.find_resumable("P008")
        assert info is not None and info.next_order == 1
        assert read.sessions(db_url)["status"].tolist() == ["aborted"]


def test_live_sessions_keep_their_heartbeat(db_url, monkeypatch):
    with Recorder(db_url, station="station-A", heartbeat_interval=0.2) as alive:
        sid = alive.start_session("P009", "human", "run", 1, level_order=LEVELS)
        started = session_time(db_url, "started_at")
        # the writer thread stamps the heartbeat: wait (generously) for one 0.5 s after the start
        deadline = time.monotonic() + 60
        while (beat := session_time(db_url, "heartbeat_at")) < started + timedelta(seconds=0.5):
            assert time.monotonic() < deadline, "no heartbeat within 60 s"
            time.sleep(0.05)
        # Another station's clock reads 0.3 s after that beat: by its start alone the session
        # would be stale (> 0.6 s), its heartbeat keeps it alive.
        with monkeypatch.context() as m:
            station_clock(m, beat + timedelta(seconds=0.3))
            with Recorder(db_url, station="station-B", stale_after=0.6) as other:
                assert other.aborted_on_start == []
                assert read.session_status(sid, db_url) == "running"
        alive.end_session(sid)
    assert read.sessions(db_url)["status"].tolist() == ["completed"]


def test_resume_refuses_what_cannot_be_resumed(db_url):
    from soclab.common.errors import BadInput

    with Recorder(db_url) as rec:
        sid = rec.start_session("P010", "human", "run", 1, level_order=LEVELS)
        for order, level in enumerate(LEVELS):
            rec.end_run(rec.start_run(sid, level, "h", order, order))
        rec.end_session(sid)
        assert rec.find_resumable("P010") is None  # all levels done
        with pytest.raises(BadInput, match="cannot be resumed"):
            rec.resume_session(sid)

        sid2 = rec.start_session("P011", "human", "run", 1, level_order=LEVELS)
        rec.end_run(rec.start_run(sid2, LEVELS[0], "h", 10, 0))
        rec.start_run(sid2, LEVELS[1], "h", 11, 1)
        rec.end_session(sid2, status="aborted")
        info = rec.find_resumable("P011")
        assert info is not None and info.next_order == 1
        rec.resume_session(sid2)
        with pytest.raises(BadInput, match="must keep"):
            rec.start_run(sid2, LEVELS[1], "h", 999, 1)  # a different seed
        rec.end_session(sid2)
