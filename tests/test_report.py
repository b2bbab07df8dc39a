"""Report: small data say what could not be estimated; enough data give GLM, GEE and MixedLM."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from soclab.analysis.report.models import crash_models, rating_models
from soclab.analysis.report.recorded import build_report
from soclab.cli.main import main
from soclab.data import read
from soclab.data.recorder import Recorder


def test_empty_database_reports_what_was_not_estimated(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'e.sqlite'}"
    with Recorder(db):
        pass
    assert main(["--db", db, "report", "--out", str(tmp_path / "rep"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert not doc["crashes"]["glm"]["estimated"] and "runs" in doc["crashes"]["glm"]["why"]
    assert not doc["ratings"]["mixedlm"]["estimated"]
    assert (tmp_path / "rep" / "report.json").exists()
    read.dispose()


def test_crash_glm_and_gee_on_level_by_kind(tmp_path):
    db = f"sqlite:///{tmp_path / 'c.sqlite'}"
    rng = np.random.Generator(np.random.PCG64(1))
    with Recorder(db) as rec:
        for p in range(4):
            for kind in ("human", "model"):
                sid = rec.start_session(
                    f"{kind[0].upper()}{p:03d}",
                    kind=kind,
                    mode="sim" if kind == "model" else "run",
                    master_seed=1,
                    summaries_only=kind == "model",
                )
                if kind == "model":
                    runs = [
                        {
                            "level_id": lv,
                            "level_hash": "h",
                            "seed": i,
                            "order": i,
                            "summary": {"crashes": int(rng.poisson(0.3))},
                        }
                        for i, lv in enumerate(["a_x", "b_y"] * 3)
                    ]
                    rec.add_runs(sid, runs)
                else:
                    for i, lv in enumerate(["a_x", "b_y"] * 3):
                        rid = rec.start_run(sid, level_id=lv, level_hash="h", seed=i, order=i)
                        n = int(rng.poisson(2.0 if lv == "a_x" else 1.0))
                        crash = np.zeros(20, dtype=bool)
                        crash[:n] = True
                        t = np.arange(1, 21)
                        rec.record_frames(
                            rid,
                            tick=t,
                            t=t / 60,
                            x=np.full(20, 400.0),
                            y=t * 3.0,
                            input=np.zeros(20, int),
                            drift=np.zeros(20),
                            crash=crash,
                            suspended=False,
                        )
                        rec.end_run(rid, status="completed", summary={"crashes": n})
                rec.end_session(sid, status="completed")
        bot = rec.start_session("B001", kind="bot", mode="run", master_seed=1)
        rid = rec.start_run(bot, level_id="a_x", level_hash="h", seed=0, order=0)
        rec.record_frames(rid, tick=1, t=1 / 60, x=400.0, y=3.0, input=0, drift=0.0, crash=True)
        rec.end_run(rid, status="completed")
        rec.end_session(bot, status="completed")
    people = build_report(db, tmp_path / "people")
    assert people["kinds"] == ["human"] and people["crashes"]["n_runs"] == 24
    assert "C(kind)" not in people["crashes"]["glm"]["formula"]  # people only: one kind
    everyone = build_report(db, tmp_path / "all", include=["bot", "model"])
    assert everyone["crashes"]["n_runs"] == 49
    doc = build_report(db, tmp_path / "rep", include=["model"])
    c = doc["crashes"]
    assert c["n_runs"] == 48 and c["glm"]["estimated"] and "C(level)" in c["glm"]["formula"]
    assert c["gee"]["estimated"] and c["gee"]["groups"] == "participant"
    assert c["glm"]["coef"]["C(kind)[T.model]"] < 0  # models crash less here, by construction
    assert (tmp_path / "rep" / "crashes_by_level_kind.md").exists()
    read.dispose()


def test_rating_models_mixedlm_and_single_participant_fallback():
    rng = np.random.Generator(np.random.PCG64(2))
    rows = []
    for p in range(5):
        off = rng.normal(0, 0.5)
        for _ in range(8):
            hl = rng.uniform(0, 1)
            rows.append(
                {
                    "participant": f"P{p}",
                    "hl_soc": hl,
                    "rating": 2 + 4 * hl + off + rng.normal(0, 0.3),
                }
            )
    tab = pd.DataFrame(rows)
    res = rating_models(tab)["mixedlm"]
    assert res["estimated"] and res["model"] == "mixedlm" and 3 < res["coef"]["hl_soc"] < 5
    one = rating_models(tab[tab["participant"] == "P0"])["mixedlm"]
    assert one["estimated"] and one["model"].startswith("ols")
    assert not rating_models(tab.iloc[:2])["mixedlm"]["estimated"]
    assert not crash_models(
        pd.DataFrame(
            {
                "participant": ["a"] * 4,
                "kind": ["human"] * 4,
                "level": ["x", "y"] * 2,
                "crashes": [0] * 4,
            }
        )
    )["glm"]["estimated"]


def test_report_include_and_participant_are_checked(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'k.sqlite'}"
    with Recorder(db) as rec:
        rec.end_session(rec.start_session("P001", "human", "run", 1), "completed")
    out = str(tmp_path / "rep")
    assert main(["--db", db, "report", "--out", out, "--include", "robots"]) == 2
    assert "unknown participant kind 'robots'" in capsys.readouterr().err
    assert main(["--db", db, "report", "--out", out, "--participant", "NOBODY"]) == 2
    assert "no session with this code" in capsys.readouterr().err
    assert main(["--db", db, "report", "--out", out, "--participant", "P001"]) == 0
    read.dispose()


def _study_session(rec, rng, code: str, kind: str, n_trials: int) -> int:
    """A completed study session of ``n_trials`` trials, each with crashes and a rating."""
    sid = rec.start_session(
        code, kind=kind, mode="run", master_seed=1, config={"study": {"id": "s"}}
    )
    for i in range(n_trials):
        level = ("a_x", "b_y", "c_z")[i % 3]
        rid = rec.start_run(sid, level_id=level, level_hash="h", seed=i, order=i)
        crashes = int(rng.integers(0, 3))
        study = {
            "id": "s",
            "trial": i,
            "block": "b",
            "base_level": level,
            "conditions": {"drift": ("on", "off")[i % 2]},
        }
        rating = float(rng.integers(1, 8))
        rec.record_probe(
            rid, tick=9, probe="end_of_trial", question="q", scale="1-7", rating=rating
        )
        rec.end_run(rid, status="completed", summary={"crashes": crashes, "study": study})
    rec.end_session(sid, status="completed")
    return sid


def test_participant_and_session_reports_hold_only_their_data(tmp_path, capsys):
    """Two bots and a person in one database: a report of one holds nobody else's runs."""
    db = f"sqlite:///{tmp_path / 'two.sqlite'}"
    rng = np.random.Generator(np.random.PCG64(3))
    with Recorder(db) as rec:
        dry01 = _study_session(rec, rng, "DRY01", "bot", 6)
        dry02 = _study_session(rec, rng, "DRY02", "bot", 36)
        person = _study_session(rec, rng, "P001", "human", 12)
    with Recorder(db) as rec:  # written by a second recorder, later
        later = _study_session(rec, rng, "DRY03", "bot", 3)
    runs = read.run_summary(db)
    run_ids = dict(runs.groupby("session_id")["run_id"].apply(set))

    doc = build_report(db, tmp_path / "dry01", participant="DRY01")
    assert doc["sessions"] == [dry01] and "bot" in doc["kinds"]
    assert doc["crashes"]["n_runs"] == 6
    crashes = pd.read_csv(tmp_path / "dry01" / "crashes_by_level_kind.csv")
    assert crashes["runs"].sum() == 6
    ratings = pd.read_csv(tmp_path / "dry01" / "study_ratings.csv")
    assert set(ratings["run_id"]) == run_ids[dry01]
    assert set(ratings["participant"]) == {"DRY01"}
    assert doc["study_ratings"]["n_ratings"] == 6
    assert doc["study_ratings"]["by_kind"]["bot"]["n_participants"] == 1
    assert doc["study_ratings"]["by_kind"]["human"]["n_ratings"] == 0  # P001 is not in it

    # --include bot with a participant named changes nothing: still only DRY01
    again = build_report(db, tmp_path / "dry01b", participant="DRY01", include=["bot", "model"])
    assert again["crashes"]["n_runs"] == 6 and again["study_ratings"]["n_ratings"] == 6

    # a person's report: the bots are not pooled in
    mine = build_report(db, tmp_path / "p001", participant="P001", include=["bot"])
    assert mine["crashes"]["n_runs"] == 12 and mine["study_ratings"]["n_ratings"] == 12
    tab = pd.read_csv(tmp_path / "p001" / "study_ratings.csv")
    assert set(tab["run_id"]) == run_ids[person]

    # one session, by id and by uuid, from the command line
    uuid = read.sessions(db).set_index("id").loc[dry02, "uuid"]
    for key in (str(dry02), uuid):
        out = tmp_path / f"s-{key[:4]}"
        assert main(["--db", db, "report", "--session", key, "--out", str(out), "--json"]) == 0
        one = json.loads(capsys.readouterr().out)
        assert one["sessions"] == [dry02] and one["crashes"]["n_runs"] == 36
        assert set(pd.read_csv(out / "study_ratings.csv")["run_id"]) == run_ids[dry02]
    assert main(["--db", db, "report", "--session", str(later), "--out", str(tmp_path / "l")]) == 0
    assert capsys.readouterr().out.startswith(f"report (session {later}) in")

    # a session that is not the participant's, or none at all: one line, exit 2
    bad = ["--db", db, "report", "--participant", "DRY01", "--session", str(dry02)]
    assert main([*bad, "--out", str(tmp_path / "x")]) == 2
    assert "no session of DRY01 with this id or uuid" in capsys.readouterr().err
    assert main(["--db", db, "report", "--session", "999", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    read.dispose()


def test_a_participant_with_pilot_sessions_only_is_reported_with_include_pilot(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'pilot.sqlite'}"
    rng = np.random.Generator(np.random.PCG64(4))
    with Recorder(db) as rec:
        sid = rec.start_session("DRY01", kind="bot", mode="pilot", master_seed=1)
        rid = rec.start_run(sid, level_id="a_x", level_hash="h", seed=0, order=0)
        rec.end_run(rid, status="completed", summary={"crashes": int(rng.integers(0, 3))})
        rec.end_session(sid, status="completed")
    argv = ["--db", db, "report", "--participant", "DRY01", "--out", str(tmp_path / "r")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--participant DRY01: only pilot sessions" in err and "--include-pilot" in err
    assert not (tmp_path / "r").exists()
    assert main([*argv, "--include-pilot", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["crashes"]["n_runs"] == 1
    read.dispose()
