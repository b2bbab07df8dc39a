"""Export to CSV/Parquet and back: the same rows, the same dtypes, on both backends."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.export import export, load_export
from soclab.data.recorder import Recorder
from soclab.data.schema import TABLES

LEVELS = ["a_cone_marked_light", "b_obstacles_left_center"]


def fill(url: str) -> None:
    """A small but complete study: a human session, a model session, a fit."""
    rng = np.random.default_rng(3)
    with Recorder(url) as rec:
        sid = rec.start_session(
            "P001",
            "human",
            "run",
            11,
            config={"a": [1, 2]},
            counterbalancing_cell=1,
            level_order=LEVELS,
            display={"width": 800, "height": 600, "refresh_hz": 60.0},
        )
        for order, level in enumerate(LEVELS):
            rid = rec.start_run(sid, level, f"{order:064d}", 100 + order, order)
            n = 400
            tick = np.arange(n)
            rec.record_frames(
                rid,
                tick=tick,
                t=tick / 60,
                x=rng.normal(400, 30, n),
                y=tick * 3.0,
                input=rng.integers(-1, 2, n),
                drift=rng.normal(0, 1, n) / 3,
                crash=rng.random(n) < 0.02,
                suspended=False,
            )
            rec.record_event(
                rid,
                3,
                "key_down",
                payload={"key": "left", "note": 'quote " and ,'},
                t_ns=2**40 + order,
            )
            rec.record_event(rid, 7, "crash", payload=None)
            rec.record_probe(
                rid,
                tick=200,
                probe="periodic",
                question="How much control, really?",
                scale="1-7",
                rating=4 + order,
                rt_ms=900.25,
            )
            rec.end_run(rid, summary={"crashes": int(order), "strategy_changes": 3})
        rec.end_session(sid)
        mid = rec.start_session(
            "M_full", "model", "sim", 12, model_params={"k": 0.5, "t": 0.3}, level_order=LEVELS[:1]
        )
        rid = rec.start_run(mid, LEVELS[0], "0" * 64, 5, 0)
        n = 100
        rec.record_frames(
            rid,
            tick=np.arange(n),
            t=np.arange(n) / 60,
            x=np.full(n, 400.0),
            y=np.arange(n) * 3.0,
            input=np.zeros(n, int),
            drift=np.zeros(n),
        )
        ll = rng.random(n)
        ll[:5] = np.nan
        rec.record_model_frames(
            rid,
            tick=np.arange(n),
            ll_soc=ll,
            hl_soc=rng.random(n),
            k=0.5,
            strategy=["aO", None] * 50,
            field_size=np.arange(n) % 3,
        )
        rec.record_probe(
            rid,
            tick=50,
            probe="periodic",
            question="q",
            scale="0-100",
            rating=42.5,
            respondent="model",
            ll_soc=0.2,
            hl_soc=0.4,
        )
        rec.end_run(rid)
        rec.end_session(mid)
        rec.record_fit("P001", "full", "de", params={"k": 0.4}, aic=10.5, n_simulations=100)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_round_trip(db_url, tmp_path, fmt):
    fill(db_url)
    out = tmp_path / "export"
    written = export(db_url, out, fmt)
    assert set(written) == {*TABLES, "run_summary"}
    assert all(p.exists() and p.suffix == f".{fmt}" for p in written.values())
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["rows"]["frame"] == 900 and manifest["rows"]["model_frame"] == 100

    loaded = load_export(out)
    for name in TABLES:
        pd.testing.assert_frame_equal(loaded[name], read.table(name, db_url), obj=name)
    pd.testing.assert_frame_equal(loaded["run_summary"], read.run_summary(db_url), obj="summary")
    assert loaded["event"]["payload"].iloc[0]["note"] == 'quote " and ,'


def test_run_summary_counts_what_was_stored(db_url):
    fill(db_url)
    s = read.run_summary(db_url)
    assert len(s) == 3
    assert (s["n_frames"] == s["summary.n_frames"]).all(), "stored frames differ from recorded"
    assert s["n_events"].tolist() == [2, 2, 0]
    assert s["mean_rating"].tolist() == [4.0, 5.0, 42.5]
    assert s["participant_kind"].tolist() == ["human", "human", "model"]
    assert s["summary.crashes"].iloc[:2].tolist() == [0, 1]
    assert (s["duration_s"] >= 0).all()


def test_export_of_an_empty_database_writes_headers(db_url, tmp_path):
    with Recorder(db_url):
        pass
    export(db_url, tmp_path / "e", "csv")
    loaded = load_export(tmp_path / "e")
    assert loaded["frame"].empty
    assert list(loaded["frame"].columns) == list(read.table("frame", db_url).columns)


def test_export_rejects_unknown_format(sqlite_url, tmp_path):
    with Recorder(sqlite_url):
        pass
    with pytest.raises(BadInput, match="format"):
        export(sqlite_url, tmp_path, "xlsx")


def test_readers_accept_numpy_run_ids(sqlite_url):
    """Ids taken from one DataFrame can be passed straight to another reader."""
    import numpy as np
    from soclab.data import read
    from soclab.data.recorder import Recorder

    with Recorder(sqlite_url) as rec:
        sid = rec.start_session(
            participant_code="NP01", kind="human", mode="pilot", master_seed=1, level_order=["a"]
        )
        rid = rec.start_run(sid, level_id="a", level_hash="h", seed=1, order=0)
        rec.record_frames(
            rid,
            tick=np.arange(1, 4),
            t=np.arange(1, 4) / 60,
            x=np.full(3, 400.0),
            y=np.arange(3.0),
            input=np.zeros(3, int),
            drift=np.zeros(3),
        )
        rec.end_run(rid)
        rec.end_session(sid)
    run_id = read.runs(sqlite_url)["id"].iloc[0]
    assert isinstance(run_id, np.integer)
    assert len(read.frames(run_id, db=sqlite_url)) == 3
