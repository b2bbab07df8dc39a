"""The Recorder and the reader API, on SQLite and on a real PostgreSQL server."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import pytest
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.provenance import config_hash
from soclab.data.recorder import Recorder
from soclab.data.store import validate_participant_code

LEVELS = ["a_cone_marked_light", "b_obstacles_left_center", "c_cone_stochastic"]


def human_session(rec: Recorder, code: str = "P001", **kw) -> int:
    args = dict(
        participant_code=code,
        kind="human",
        mode="run",
        master_seed=42,
        config={"probe_every_s": 10, "levels": LEVELS},
        counterbalancing_cell=3,
        level_order=LEVELS,
        display={"width": 1280, "height": 800, "refresh_hz": 59.94, "driver": "x11"},
    )
    args.update(kw)
    return rec.start_session(**args)


def synthetic_frames(n: int, start: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    tick = np.arange(start, start + n)
    return dict(
        tick=tick,
        t=tick / 60.0,
        x=400.0 + rng.normal(0, 20, n),
        y=tick * 3.0,
        input=rng.integers(-1, 2, n),
        drift=rng.choice([0.0, 30.0, -60.0], n),
        crash=rng.random(n) < 0.01,
        suspended=rng.random(n) < 0.1,
    )


def test_human_session_round_trip(db_url):
    with Recorder(db_url) as rec:
        sid = human_session(rec)
        rid = rec.start_run(sid, level_id=LEVELS[0], level_hash="ab" * 32, seed=123, order=0)
        data = synthetic_frames(300)
        # the participant app records one tick at a time ...
        for i in range(100):
            rec.record_frames(rid, **{k: v[i].item() for k, v in data.items()})
        # ... a replay or a model many ticks at once
        rec.record_frames(rid, **{k: v[100:] for k, v in data.items()})
        rec.record_event(rid, 5, "key_down", payload={"key": "left"}, t_ns=123_456_789_012)
        rec.record_event(rid, 9, "key_up", payload={"key": "left"}, t_ns=123_456_999_012)
        rec.record_probe(
            rid,
            tick=120,
            probe="periodic",
            question="How much control did you feel?",
            scale="1-7",
            rating=5,
            rt_ms=1830.5,
            respondent="human",
        )
        rec.end_run(
            rid, status="completed", summary={"crashes": np.int64(2), "strategy_changes": 4}
        )
        rec.record_event(None, None, "pause", payload={"s": 30}, session_id=sid)
        rec.end_session(sid, status="completed")

    sessions = read.sessions(db_url)
    assert len(sessions) == 1
    s = sessions.iloc[0]
    assert (s.participant_code, s.participant_kind, s["mode"], s.status) == (
        "P001",
        "human",
        "run",
        "completed",
    )
    assert s.master_seed == 42 and s.counterbalancing_cell == 3
    assert s.level_order == LEVELS
    assert (s.display_width, s.display_height, s.refresh_hz) == (1280, 800, 59.94)
    assert s.display["driver"] == "x11"
    assert s.config_hash == config_hash({"probe_every_s": 10, "levels": LEVELS})
    assert s.software_version and not s.summaries_only and s.model_params is None
    assert s.ended_at >= s.started_at

    runs = read.runs(db_url)
    r = runs.iloc[0]
    assert (r.level_id, r.level_hash, r.seed, r.order, r.attempt, r.status) == (
        LEVELS[0],
        "ab" * 32,
        123,
        0,
        0,
        "completed",
    )
    assert r.summary == {"crashes": 2, "strategy_changes": 4, "n_frames": 300, "n_model_frames": 0}

    frames = read.frames(rid, db_url)
    expected = pd.DataFrame({"run_id": rid, **data})
    expected["input"] = expected["input"].astype("int64")
    pd.testing.assert_frame_equal(frames, expected, check_dtype=True)

    ev = read.events(db=db_url, session_id=sid)
    assert ev["kind"].tolist() == ["key_down", "key_up", "pause"]
    assert ev["t_ns"].tolist()[:2] == [123_456_789_012, 123_456_999_012]
    assert ev["payload"].iloc[0] == {"key": "left"}
    assert pd.isna(ev["run_id"].iloc[2]) and ev["session_id"].eq(sid).all()

    pr = read.probes(rid, db_url).iloc[0]
    assert (pr.tick, pr.probe, pr.scale, pr.rating, pr.rt_ms, pr.respondent) == (
        120,
        "periodic",
        "1-7",
        5.0,
        1830.5,
        "human",
    )


def test_model_session_with_model_frames(db_url):
    n = 500
    rng = np.random.default_rng(7)
    ll = rng.random(n)
    ll[10] = np.nan  # undefined values become NULL, on both backends
    strategy = np.array(["aO", None, "stay", "OaO", None] * 100, dtype=object)
    params = {"variant": "full", "k": 0.5, "threshold": 0.3}
    with Recorder(db_url) as rec:
        sid = rec.start_session(
            "M_full_k05", "model", "sim", 7, model_params=params, level_order=LEVELS[:1]
        )
        rid = rec.start_run(sid, LEVELS[0], "h" * 64, 99, 0)
        rec.record_frames(rid, **synthetic_frames(n))
        rec.record_model_frames(
            rid,
            tick=np.arange(n),
            ll_soc=ll,
            hl_soc=np.full(n, 0.5),
            k=0.5,
            f=rng.random(n),
            pi=rng.random(n),
            drift_estimate=rng.normal(size=n),
            goal_x=rng.uniform(250, 550, n),
            strategy=strategy,
            field_size=rng.integers(0, 4, n),
        )
        rec.record_probe(
            rid,
            tick=200,
            probe="p1",
            question="q",
            scale="0-100",
            rating=55.0,
            respondent="model",
            ll_soc=0.4,
            hl_soc=0.55,
            marker_path=[[1, 2], [3, 4]],
        )
        rec.end_run(rid)
        rec.end_session(sid)

    s = read.sessions(db_url).iloc[0]
    assert s.participant_kind == "model" and s.model_params == params and s.display is None
    mf = read.model_frames(rid, db_url)
    assert len(mf) == n and mf["tick"].tolist() == list(range(n))
    assert np.isnan(mf["ll_soc"].iloc[10]) and np.allclose(mf["ll_soc"].drop(10), np.delete(ll, 10))
    assert (mf["k"] == 0.5).all()
    assert mf["strategy"].isna().sum() == 200 and mf["strategy"].iloc[0] == "aO"
    p = read.probes(rid, db_url).iloc[0]
    assert p.respondent == "model" and p.hl_soc == 0.55 and p.marker_path == [[1, 2], [3, 4]]


def test_summaries_only_session(db_url):
    with Recorder(db_url) as rec:
        sid = rec.start_session(
            "M_grid", "model", "sim", 1, model_params={"k": 0.3}, summaries_only=True
        )
        ids = rec.add_runs(
            sid,
            [
                {
                    "level_id": LEVELS[i % 3],
                    "level_hash": "h",
                    "seed": 1000 + i,
                    "order": i,
                    "summary": {"crashes": i % 4, "strategy_changes": 2},
                }
                for i in range(60)
            ],
        )
        rid = rec.start_run(sid, LEVELS[0], "h", 5, 60)
        with pytest.raises(ValueError, match="summaries-only"):
            rec.record_frames(rid, tick=0, t=0.0, x=0.0, y=0.0, input=0, drift=0.0)
        rec.end_run(rid, summary={"crashes": 0})
        rec.end_session(sid)
    assert len(ids) == 60 and len(set(ids)) == 60
    runs = read.runs(db_url)
    assert len(runs) == 61 and (runs["status"] == "completed").all()
    assert runs.set_index("id").loc[ids[5], "summary"] == {"crashes": 1, "strategy_changes": 2}
    assert bool(read.sessions(db_url).iloc[0].summaries_only)
    assert read.frames(db=db_url).empty


def test_frames_are_flushed_within_a_second_without_being_asked(db_url):
    with Recorder(db_url) as rec:
        sid = human_session(rec)
        rid = rec.start_run(sid, LEVELS[0], "h", 1, 0)
        for i in range(30):
            rec.record_frames(rid, tick=i, t=i / 60, x=1.0, y=2.0, input=1, drift=0.0)
        deadline = time.monotonic() + 1.0
        seen = 0
        while time.monotonic() < deadline and seen < 30:
            time.sleep(0.05)
            seen = len(read.frames(rid, db_url))
        assert seen == 30
        rec.end_run(rid)
        rec.end_session(sid)


def test_fit_is_stored_with_provenance(db_url):
    with Recorder(db_url) as rec:
        sid = human_session(rec)
        rec.end_session(sid)
        fid = rec.record_fit(
            "P001",
            "full",
            "pybads",
            params={"k": 0.41, "threshold": 0.62},
            uncertainty={"k_sd": 0.05},
            objective=123.4,
            loglik=-123.4,
            aic=250.8,
            bic=255.1,
            n_simulations=2000,
            config={"levels": LEVELS},
        )
        with pytest.raises(BadInput, match="does not exist"):
            rec.record_fit("NOPE", "full", "x", params={})
    f = read.fits(db_url).iloc[0]
    assert (
        f.id == fid and f.participant_code == "P001" and f.params == {"k": 0.41, "threshold": 0.62}
    )
    assert (f.aic, f.bic, f.n_simulations) == (250.8, 255.1, 2000) and f.software_version


@pytest.mark.parametrize("code", ["", "A", "Jane Doe", "x" * 33, "P00;1", "Müller"])
def test_participant_codes_are_pseudonyms(code):
    with pytest.raises(BadInput, match="participant code"):
        validate_participant_code(code)


def test_misuse_is_refused(sqlite_url):
    with Recorder(sqlite_url) as rec:
        with pytest.raises(BadInput, match="participant code"):
            human_session(rec, code="Jane Doe")
        sid = human_session(rec)
        with pytest.raises(BadInput, match="already has a running session"):
            human_session(rec)
        with pytest.raises(BadInput, match="level order"):
            rec.start_run(sid, LEVELS[1], "h", 1, 0)
        rid = rec.start_run(sid, LEVELS[0], "h", 1, 0)
        rec.record_frames(rid, tick=5, t=0.0, x=0.0, y=0.0, input=0, drift=0.0)
        with pytest.raises(ValueError, match="tick"):
            rec.record_frames(rid, tick=5, t=0.0, x=0.0, y=0.0, input=0, drift=0.0)
        with pytest.raises(ValueError, match="increase"):
            rec.record_frames(rid, **synthetic_frames(3, start=4))
        with pytest.raises(ValueError, match="input"):
            rec.record_frames(rid, tick=6, t=0.0, x=0.0, y=0.0, input=2, drift=0.0)
        with pytest.raises(ValueError, match="finite"):
            rec.record_frames(rid, tick=7, t=0.0, x=float("nan"), y=0.0, input=0, drift=0.0)
        with pytest.raises(ValueError, match="scale"):
            rec.record_probe(rid, tick=1, probe="p", question="q", scale="1-7", rating=9)
        with pytest.raises(ValueError, match="not started"):
            rec.record_frames(rid + 100, tick=1, t=0.0, x=0.0, y=0.0, input=0, drift=0.0)
        with pytest.raises(BadInput, match="level hash"):
            rec.start_run(sid, LEVELS[1], "sha256:" + "0" * 64, 1, 1)  # too long for its column
        with pytest.raises(BadInput, match="strategy"):
            rec.record_model_frames(rid, tick=np.arange(2), strategy=["aO", "x" * 17])
        with pytest.raises(BadInput, match="event kind"):
            rec.record_event(rid, 1, "k" * 33)
        rec.end_run(rid)
        with pytest.raises(ValueError, match="ended"):
            rec.record_frames(rid, tick=8, t=0.0, x=0.0, y=0.0, input=0, drift=0.0)
        with pytest.raises(BadInput, match="model"):
            human_session(rec, code="P002", summaries_only=True)
        rec.end_session(sid)
    # nothing half-written: the one valid frame is there, nothing else
    assert read.frames(rid, sqlite_url)["tick"].tolist() == [5]


def test_close_without_end_marks_the_session_aborted(db_url):
    rec = Recorder(db_url)
    sid = human_session(rec)
    rid = rec.start_run(sid, LEVELS[0], "h", 1, 0)
    rec.record_frames(rid, **synthetic_frames(50))
    rec.close()
    s = read.sessions(db_url).iloc[0]
    assert s.status == "aborted"
    assert read.runs(db_url).iloc[0].status == "aborted"
    assert len(read.frames(rid, db_url)) == 50
    assert "session_aborted" in read.events(db=db_url)["kind"].tolist()
