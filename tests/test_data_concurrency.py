"""Several processes on one database: two stations writing, an analyst reading meanwhile."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from soclab.data import read

REPO = Path(__file__).resolve().parents[1]
LEVELS = ["a_cone_marked_light", "b_obstacles_left_center", "c_cone_stochastic"]

# One testing station: waits for the start signal, then records a whole session.
# x encodes (station, order) and y the tick, so mixed-up rows would show.
STATION = r"""
import json, os, sys, time
import numpy as np
from soclab.data.recorder import Recorder
a = json.loads(sys.argv[1])
def wait_for(path):
    deadline = time.monotonic() + 120
    while not os.path.exists(path):
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.005)
open(f"{a['go']}.ready-{a['k']}", "w").close()
wait_for(a["go"])
rec = Recorder(a["url"], station=f"station-{a['k']}")
sid = rec.start_session(f"P{a['k']:03d}", "human", "run", master_seed=a["k"], level_order=a["levels"])
if a["meet"]:  # both sessions open before either records: they surely overlap
    open(f"{a['go']}.open-{a['k']}", "w").close()
    for other in a["meet"]:
        wait_for(f"{a['go']}.open-{other}")
for order, level in enumerate(a["levels"]):
    rid = rec.start_run(sid, level, "h", seed=order, order=order)
    for start in range(0, a["ticks"], 60):
        tick = np.arange(start, start + 60)
        rec.record_frames(rid, tick=tick, t=tick / 60, x=np.full(60, a["k"] * 1000.0 + order),
                          y=tick * 1.0, input=np.zeros(60, int), drift=np.zeros(60))
        rec.record_event(rid, start, "second", payload={"k": a["k"]})
        time.sleep(a["pause"])
    rec.end_run(rid, summary={"station": a["k"]})
rec.end_session(sid)
print(sid, flush=True)
"""


def launch(
    url: str, k: int, go: Path, ticks: int, pause: float, meet: tuple[int, ...] = ()
) -> subprocess.Popen[str]:
    """A station process; with ``meet`` it records only once those stations' sessions are open."""
    args = {"url": url, "k": k, "go": str(go), "levels": LEVELS, "ticks": ticks, "pause": pause}
    args["meet"] = list(meet)
    return subprocess.Popen(
        [sys.executable, "-c", STATION, json.dumps(args)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
def test_two_stations_record_into_one_database_at_once(db_url, tmp_path):
    """Both start on an empty database (racing to build the schema) and write in parallel."""
    go = tmp_path / "go"
    ticks = 1800  # 30 s of play per level
    procs = [launch(db_url, k, go, ticks, pause=0.01, meet=(3 - k,)) for k in (1, 2)]
    deadline = time.monotonic() + 120  # both imported and waiting at the start line
    while not all(Path(f"{go}.ready-{k}").exists() for k in (1, 2)):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.02)
    go.touch()
    results = [p.communicate(timeout=120) for p in procs]
    for p, (_, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err

    sessions = read.sessions(db_url)
    assert sorted(sessions["participant_code"]) == ["P001", "P002"]
    assert (sessions["status"] == "completed").all()
    spans = sessions[["started_at", "ended_at"]].to_string()
    assert sessions["started_at"].max() < sessions["ended_at"].min(), f"no overlap:\n{spans}"
    runs = read.runs(db_url)
    assert len(runs) == 6 and (runs["status"] == "completed").all()
    frames = read.frames(db=db_url)
    assert len(frames) == 6 * ticks
    by_session = dict(zip(sessions["id"], sessions["master_seed"], strict=True))
    for run in runs.itertuples():
        k = by_session[run.session_id]
        f = frames[frames["run_id"] == run.id]
        assert f["tick"].tolist() == list(range(ticks))
        assert (f["x"] == k * 1000.0 + run.order).all(), "rows of another station/run mixed in"
        assert run.summary["station"] == k and run.summary["n_frames"] == ticks
    events = read.events(db=db_url)
    assert len(events) == 6 * ticks // 60
    for ev in events.itertuples():
        assert ev.payload["k"] == by_session[ev.session_id]


@pytest.mark.slow
def test_analysis_reads_sqlite_while_a_station_writes(sqlite_url, tmp_path):
    """WAL: readers neither block nor are blocked by the recording station."""
    go = tmp_path / "go"
    go.touch()
    ticks = 1800
    proc = launch(sqlite_url, 1, go, ticks, pause=0.03)  # 3 levels of ~1 s, flushed every 0.5 s
    try:
        seen: list[int] = []
        slowest = 0.0
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            if not os.path.exists(sqlite_url.removeprefix("sqlite:///")):
                time.sleep(0.05)
                continue
            t0 = time.perf_counter()
            try:
                n = len(read.frames(db=sqlite_url))
            except Exception as exc:  # the schema may not be built yet at the very start
                if "no soclab schema" in str(exc) or "no such table" in str(exc):
                    time.sleep(0.05)
                    continue
                raise
            slowest = max(slowest, time.perf_counter() - t0)
            seen.append(n)
            time.sleep(0.05)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
    assert seen == sorted(seen), "a reader saw rows disappear"
    assert len({n for n in seen if 0 < n < 3 * ticks}) >= 3, f"no reads during writing: {seen}"
    assert len(read.frames(db=sqlite_url)) == 3 * ticks
    assert slowest < 2.0, f"a read waited {slowest:.2f} s for the writer"
