"""Report: the end-of-trial rating model of study runs, people next to the model."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from soclab.analysis.report.recorded import build_report
from soclab.analysis.report.study import fit_kind
from soclab.cli.main import main
from soclab.data import read
from soclab.data.recorder import Recorder

LEVELS = ("a_x", "b_y", "c_z")
TRUE = {"crash": -1.5, "drift[on]": -0.8, "input_noise[weak]": -0.4, "input_noise[strong]": -1.0}


def rating_of(rng, offset: float, crash: int, drift: str, noise: str, effects: dict) -> float:
    mean = 5.0 + offset + effects["crash"] * crash + effects["drift[on]"] * (drift == "on")
    mean += {"none": 0.0, "weak": effects["input_noise[weak]"]}.get(
        noise, effects["input_noise[strong]"]
    )
    return float(np.clip(np.round(mean + rng.normal(0, 0.5)), 1, 7))


def add_study_session(rec, rng, code, kind, effects, crash_rate, played_as=None):
    """One session of 18 trials (3 levels x drift x noise) with one end-of-trial rating each."""
    config = {"study": {"id": "synthetic", "participant": played_as or code}}
    sid = rec.start_session(
        code,
        kind=kind,
        mode="sim" if kind == "model" else "run",
        master_seed=1,
        config=config,
        summaries_only=kind == "model",
    )
    offset = rng.normal(0, 0.6)
    cells = [(lv, d, n) for lv in LEVELS for d in ("on", "off") for n in ("none", "weak", "strong")]
    for i, (lv, drift, noise) in enumerate(cells):
        crashes = int(rng.random() < crash_rate) * int(rng.integers(1, 3))
        study = {
            "id": "synthetic",
            "trial": i,
            "block": "b",
            "base_level": lv,
            "conditions": {"drift": drift, "input_noise": noise},
        }
        rid = rec.start_run(sid, level_id=f"{lv}-{i}", level_hash="h", seed=i, order=i)
        rating = rating_of(rng, offset, int(crashes > 0), drift, noise, effects)
        rec.record_probe(
            rid, tick=100, probe="end_of_trial", question="q", scale="1-7", rating=rating
        )
        rec.record_probe(rid, tick=50, probe="mid", question="q", scale="1-7", rating=1.0)
        rec.end_run(rid, status="completed", summary={"crashes": crashes, "study": study})
    rec.end_session(sid, status="completed")


@pytest.fixture(scope="module")
def study_db(tmp_path_factory):
    db = f"sqlite:///{tmp_path_factory.mktemp('rs') / 'study.sqlite'}"
    rng = np.random.Generator(np.random.PCG64(5))
    with Recorder(db) as rec:
        for p in range(10):
            add_study_session(rec, rng, f"P{p:03d}", "human", TRUE, crash_rate=0.35)
        model = {"crash": -0.3, "drift[on]": -0.2, "input_noise[weak]": 0.0}
        model["input_noise[strong]"] = -0.5
        for p in range(4):  # the model never crashes here: its crash term cannot be estimated
            add_study_session(rec, rng, "model-full-k50-t50", "model", model, 0.0, f"P{p:03d}")
    yield db
    read.dispose()


def test_people_and_model_are_fitted_side_by_side_and_recover_the_effects(study_db, tmp_path):
    doc = build_report(study_db, tmp_path / "rep", include=["model"])
    res = doc["study_ratings"]
    people, model = res["by_kind"]["human"], res["by_kind"]["model"]
    assert people["estimated"] and people["n_ratings"] == 180 and people["n_participants"] == 10
    assert people["model"].startswith("mixedlm")
    for term, value in TRUE.items():  # the CI covers the effect the ratings were made with
        c = people["coef"][term]
        assert c["ci_low"] < value < c["ci_high"], (term, c)
    assert (
        people["coef"]["crash"]["ci_high"] < 0
        and people["coef"]["input_noise[strong]"]["ci_high"] < 0
    )
    # the model's side: four simulated participants under one model code, crash not estimable
    assert model["estimated"] and model["n_participants"] == 4 and model["n_ratings"] == 72
    assert (
        model["not_estimable"] == {"crash": "no trial had a crash"} and "crash" not in model["coef"]
    )
    md = (tmp_path / "rep" / "study_ratings_side_by_side.md").read_text()
    assert "people (95% CI)" in md and "model (95% CI)" in md
    assert "n/e: no trial had a crash" in md
    long = pd.read_csv(tmp_path / "rep" / "study_ratings_coefficients.csv")
    row = long[(long["kind"] == "human") & (long["term"] == "crash")].iloc[0]
    assert row["estimate"] == pytest.approx(people["coef"]["crash"]["estimate"])
    assert (tmp_path / "rep" / "study_ratings_side_by_side.png").stat().st_size > 5000


def test_people_only_unless_the_model_is_included_and_the_cli_says_so(study_db, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["--db", study_db, "report", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "human: 180 ratings, 10 participants: crash -" in text
    assert "model: not estimated — not analysed: add --include model" in text
    assert (
        main(["--db", study_db, "report", "--out", str(out), "--participant", "P003", "--json"])
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    one = doc["study_ratings"]["by_kind"]["human"]
    assert one["n_ratings"] == 18 and one["model"].startswith("ols (one participant")


def test_no_human_data_is_said(tmp_path):
    db = f"sqlite:///{tmp_path / 'm.sqlite'}"
    rng = np.random.Generator(np.random.PCG64(2))
    with Recorder(db) as rec:
        add_study_session(rec, rng, "model-full-k50-t50", "model", TRUE, 0.3, "P001")
    doc = build_report(db, tmp_path / "rep", include=["model"])
    human = doc["study_ratings"]["by_kind"]["human"]
    assert not human["estimated"] and human["why"].startswith("no human data")
    assert doc["study_ratings"]["by_kind"]["model"]["estimated"]
    read.dispose()


def _tab(n: int, **cols) -> pd.DataFrame:
    rng = np.random.Generator(np.random.PCG64(n))
    base = {
        "participant": [f"P{i % 3}" for i in range(n)],
        "crash": (np.arange(n) % 2).astype(int),
        "drift": np.where(np.arange(n) % 4 < 2, "on", "off"),
        "input_noise": np.array(["none", "weak", "strong"])[np.arange(n) % 3],
        "level": np.array(["a", "b"])[(np.arange(n) // 6) % 2],
        "rating": rng.integers(1, 8, n).astype(float),
    }
    return pd.DataFrame(base | cols)


@pytest.mark.parametrize(
    ("tab", "why"),
    [
        (_tab(0), "no end-of-trial ratings"),
        (_tab(6), "too few ratings: 6 for 5 coefficients"),
        (_tab(24, rating=5.0), "every rating is 5"),
    ],
)
def test_what_cannot_be_estimated_is_said(tab, why):
    res = fit_kind(tab)
    assert not res["estimated"] and res["why"].startswith(why)


def test_terms_that_do_not_vary_or_are_aliased_are_named():
    tab = _tab(36, drift="on")
    tab["crash"] = (tab["level"] == "b").astype(int)  # crash only and always in level b
    res = fit_kind(tab)
    assert res["estimated"]
    assert res["not_estimable"]["drift"] == "not varied: every trial has drift=on"
    assert "aliased" in res["not_estimable"]["level[b]"] and "crash" in res["coef"]


def test_a_random_intercept_at_zero_is_said():
    """Simulated participants sharing parameters need not differ: the fit says so."""
    one = _tab(24)
    one["rating"] = np.clip(5 - 2 * one["crash"] + np.array([0, 1, -1, 0, 1, 0] * 4), 1, 7)
    tab = pd.concat([one.assign(participant=f"P{p}") for p in range(3)], ignore_index=True)
    res = fit_kind(tab.astype({"rating": float}))
    assert res["estimated"] and res["group_var"] < 1e-6
    assert any("random-intercept variance ~0" in n for n in res["notes"])
    # the participants are the same, so the model matches what OLS gives
    import statsmodels.api as sm
    from soclab.analysis.report.study import design

    x, _ = design(tab)
    ols = sm.OLS(tab["rating"].to_numpy(float), x).fit()
    assert res["coef"]["crash"]["estimate"] == pytest.approx(ols.params["crash"], abs=1e-6)
