"""Report: small data say what could not be estimated; enough data give GLM, GEE and MixedLM."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from soclab.analysis.report.recorded import build_report, crash_models, rating_models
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
