"""Benchmarks of the recorder (docs/design.md §9), for ``soclab bench``; never timed tests.

:func:`bench_recorder` measures

* ``tick_*_ms``: what recording costs the caller's 60 Hz loop per tick — one
  frame, one model frame and every tenth tick an event, paced at 60 Hz so that
  the writer thread flushes concurrently as it would in the app (target: < 0.5 ms);
* ``bulk_frames_per_s``: frames/s from handing the recorder numpy arrays to
  their commit (target: ≥ 100 000 frames/s on SQLite);
* ``raw_insert_frames_per_s``: the database's own bulk-insert rate
  (executemany on SQLite, COPY on PostgreSQL), for comparison.

It uses a throw-away SQLite file unless ``url`` names another database.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from soclab.common.clock import DT, TICK_HZ
from soclab.data.columns import FRAME_COLUMNS
from soclab.data.recorder import Recorder
from soclab.data.writer import bulk_insert


def bench_recorder(
    url: str | None = None, ticks: int = 300, bulk_frames: int = 300_000
) -> dict[str, Any]:
    """Run both measurements; returns a flat dict of figures (see module docstring)."""
    with tempfile.TemporaryDirectory(prefix="soclab-bench-") as tmp:
        db = url or f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        rec = Recorder(db, station="bench", min_free_bytes=0)
        try:
            sid = rec.start_session(
                "BENCH", "model", "sim", 0, model_params={"bench": True}, level_order=[]
            )
            tick_costs = _per_tick(rec, sid, ticks)
            bulk = _bulk(rec, sid, bulk_frames)
            raw = _raw(rec, sid, bulk_frames)
            rec.end_session(sid)
        finally:
            rec.close()
        backend = rec.engine.dialect.name
    costs_ms = np.asarray(tick_costs) / 1e6
    # Prefixed, because soclab bench merges every layer's figures into one document.
    return {
        "recorder_backend": backend,
        "recorder_ticks": int(ticks),
        "recorder_tick_mean_ms": float(costs_ms.mean()),
        "recorder_tick_p99_ms": float(np.percentile(costs_ms, 99)),
        "recorder_tick_max_ms": float(costs_ms.max()),
        "recorder_tick_target_ms": 0.5,
        "recorder_bulk_frames": int(bulk_frames),
        "recorder_bulk_frames_per_s": float(bulk),
        "recorder_bulk_target_frames_per_s": 100_000,
        "recorder_raw_insert_frames_per_s": float(raw),
    }


def _per_tick(rec: Recorder, sid: int, ticks: int) -> list[int]:
    """Nanoseconds spent in recording calls per tick, at 60 Hz pacing."""
    rid = rec.start_run(sid, "bench", "0" * 64, 1, 0)
    rng = np.random.default_rng(0)
    xs = 400.0 + rng.normal(0.0, 10.0, ticks)
    costs: list[int] = []
    due = time.perf_counter()
    for tick in range(ticks):
        t0 = time.perf_counter_ns()
        rec.record_frames(
            rid,
            tick=tick,
            t=tick / TICK_HZ,
            x=float(xs[tick]),
            y=3.0 * tick,
            input=tick % 3 - 1,
            drift=30.0,
            crash=False,
            suspended=False,
        )
        rec.record_model_frames(
            rid,
            tick=tick,
            ll_soc=0.8,
            hl_soc=0.7,
            k=0.5,
            f=1.2,
            pi=3.4,
            drift_estimate=29.0,
            goal_x=400.0,
            strategy="aO",
            field_size=2,
        )
        if tick % 10 == 0:
            rec.record_event(rid, tick, "key_down", payload={"key": "left"}, t_ns=t0)
        costs.append(time.perf_counter_ns() - t0)
        due += DT
        time.sleep(max(0.0, due - time.perf_counter()))
    rec.end_run(rid)
    return costs


def _bulk(rec: Recorder, sid: int, n: int) -> float:
    """Frames/s through the recorder: arrays in, committed out."""
    runs = 10
    per_run = n // runs
    tick = np.arange(per_run)
    cols = dict(
        tick=tick,
        t=tick / TICK_HZ,
        x=np.full(per_run, 400.0),
        y=tick * 3.0,
        input=(tick % 3 - 1),
        drift=np.zeros(per_run),
        crash=np.zeros(per_run, dtype=bool),
        suspended=np.zeros(per_run, dtype=bool),
    )
    rids = [rec.start_run(sid, "bench", "0" * 64, 2, 1 + i) for i in range(runs)]
    t0 = time.perf_counter()
    for rid in rids:
        rec.record_frames(rid, **cols)
    rec.flush(timeout=600)
    elapsed = time.perf_counter() - t0
    for rid in rids:
        rec.end_run(rid)
    return runs * per_run / elapsed


def _raw(rec: Recorder, sid: int, n: int) -> float:
    """Frames/s of the backend's bulk insert itself, from ready-made tuples."""
    rid = rec.start_run(sid, "bench", "0" * 64, 3, 100)
    rows = [(rid, i, i / TICK_HZ, 400.0, 3.0 * i, 0, 0.0, False, False) for i in range(n)]
    t0 = time.perf_counter()
    with rec.engine.connect() as conn:
        conn.execution_options(sqlite_immediate=True)
        with conn.begin():
            bulk_insert(conn, "frame", FRAME_COLUMNS, rows)
    elapsed = time.perf_counter() - t0
    rec.end_run(rid, summary={"n_frames": n})
    return n / elapsed


if __name__ == "__main__":  # python -m data.bench
    import json
    import sys

    print(json.dumps(bench_recorder(sys.argv[1] if len(sys.argv) > 1 else None), indent=2))
