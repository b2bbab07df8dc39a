"""``soclab fit --all`` / several codes: one bank, one table; the identifiability line."""

from __future__ import annotations

import csv
import json
import tomllib

import numpy as np
import pytest
from scipy import stats
from soclab.analysis.fit.bank import LATTICE, Observed
from soclab.analysis.fit.identify import PRIOR_SD, identifiability, not_identified
from soclab.analysis.fit.optimise import FitSettings, fit_observed
from soclab.cli.main import main
from soclab.data import read
from soclab.data.recorder import Recorder
from soclab.experiment.rows import stacked_frame_columns
from soclab.levels.format import parse_level
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate

#: Short levels (a few hundred ticks each), stored with the session as a study stores
#: its trial levels, so that a fit's bank costs seconds.
SHORT = (
    '[level]\nid = "{id}"\nlength = 900\n'
    "[walls]\nleft = [[250, 0], [250, 900]]\nright = [[550, 0], [550, 900]]\n"
    "[[obstacles]]\nx = {x}\ny = 600\nr = 25\n"
    '[[drift]]\ny0 = 300\ny1 = 500\nstrength = 60\ndirection = "left"\n'
)
TEXTS = [SHORT.format(id="short_a", x=400), SHORT.format(id="short_b", x=330)]
FAST = ["--sim-reps", "2", "--starts", "1", "--popsize", "2", "--maxiter", "2", "--workers", "1"]


def record_human(db: str, code: str, params: ModelParams, seeds: list[int]) -> None:
    """Simulated runs of ``params`` on the short levels, stored as a human session."""
    levels = [parse_level(tomllib.loads(t), "short level") for t in TEXTS]
    with Recorder(db) as rec:
        sid = rec.start_session(
            code,
            kind="human",
            mode="run",
            master_seed=1,
            config={"level_files": {lv.id: t for lv, t in zip(levels, TEXTS, strict=True)}},
        )
        order = 0
        for level in levels:
            res = simulate(level, params, seeds, record_frames=True)
            for i, seed in enumerate(seeds):
                n = int(res.ticks[i])
                rid = rec.start_run(sid, level.id, level.content_hash, seed=seed, order=order)
                rec.record_frames(rid, **stacked_frame_columns(res.frames, n, i))
                rec.end_run(rid)
                order += 1
        rec.end_session(sid)


@pytest.mark.slow
def test_fit_all_writes_one_table_with_one_bank(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'pilot.sqlite'}"
    record_human(db, "P001", ModelParams.full(k=0.2, threshold=0.8), [11])
    record_human(db, "P002", ModelParams.full(k=0.8, threshold=0.3), [12])
    record_human(db, "P003", ModelParams.baseline(), [13])
    with Recorder(db) as rec:  # a participant without runs gets a row that says so
        rec.end_session(rec.start_session("P004", kind="human", mode="run", master_seed=1))
    out_csv = tmp_path / "fits.csv"
    assert main(["--db", db, "fit", "--all", "--out", str(out_csv), "--json", *FAST]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["code"] for r in doc["table"]] == ["P001", "P002", "P003", "P004"]
    assert doc["fitted"] == 3 and doc["participants"] == 4
    bank_dir = tmp_path / "fit-bank"
    assert doc["bank_dir"] == str(bank_dir) and len(list(bank_dir.glob("*.npz"))) == 2
    # one bank: the first participant simulates the grid, the others read it
    first, *others = doc["fits"]
    assert first["bank"]["points_read"] == 0 and first["n_simulated_runs"] > 0
    for f in others:
        assert f["bank"]["points_read"] > 0
        assert f["n_simulated_runs"] < first["n_simulated_runs"]
    assert doc["table"][3]["flags"].startswith("not fitted: participant 'P004'")
    assert doc["table"][0]["levels"] == 2 and doc["table"][0]["runs"] == 2
    for row, fit in zip(doc["table"][:3], doc["fits"], strict=True):
        assert row["aic"] == pytest.approx(fit["aic"]) and row["k"] == fit["k"]
        assert row["k_lo95"] <= row["k_mean"] <= row["k_hi95"]
        assert row["preferred"] in ("full", "baseline")
    rows = list(csv.DictReader(out_csv.open()))
    assert [r["code"] for r in rows] == ["P001", "P002", "P003", "P004"]
    assert list(rows[0]) == doc["columns"]
    assert float(rows[1]["baseline_bic"]) == pytest.approx(doc["table"][1]["baseline_bic"])
    assert len(read.fits(db)) == 2 * 3  # full and baseline per fitted participant
    # the text table: a header and a row per participant; a second run reads the whole bank
    assert main(["--db", db, "fit", "P001", "P002", "--no-record", *FAST]) == 0
    text = capsys.readouterr().out
    assert "fit of 2 of 2 participants" in text and "0 simulated runs" in text
    lines = text.splitlines()
    assert lines[1].split()[:3] == ["code", "runs", "K"]
    assert [ln.split()[0] for ln in lines[2:4]] == ["P001", "P002"]
    read.dispose()


def test_fit_all_and_codes_are_bad_input_together_or_on_an_empty_db(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'e.sqlite'}"
    with Recorder(db):
        pass
    assert main(["--db", db, "fit", "--all", "P001", *FAST]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["--db", db, "fit", *FAST]) == 2
    assert "--all" in capsys.readouterr().err
    assert main(["--db", db, "fit", "--all", *FAST]) == 2
    assert "no human participant" in capsys.readouterr().err
    read.dispose()


@pytest.mark.slow
def test_single_fit_says_when_the_data_cannot_identify_a_parameter(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'one.sqlite'}"
    record_human(db, "P010", ModelParams.full(k=0.5, threshold=0.5), [21])
    assert main(["--db", db, "fit", "P010", "--no-record", *FAST]) == 0
    text = capsys.readouterr().out
    flagged = [ln for ln in text.splitlines() if "not identified by these data" in ln]
    assert len(flagged) == 1
    assert "about 10 runs per level for r >= 0.8 (20 for a margin)" in flagged[0]
    assert "this participant has 1 on their least-played level" in flagged[0]
    read.dispose()


class CountBank:
    """A bank whose counts are Poisson draws with means that move with K and T (CRN)."""

    def __init__(self, level_ids: list[str], reps: int, slope: float) -> None:
        self.level_ids, self.reps, self.slope = level_ids, reps, slope
        self.n_simulated_runs = 0
        self.rep_counts = np.full(len(level_ids), reps)  # every level its own base, R runs
        self.groups = np.arange(len(level_ids))

    def ensure(self, indices) -> None:
        """Nothing to simulate: the counts are drawn when asked for."""

    def stats(self, indices):
        out = []
        for idx in indices:
            k, t = (0.5, 0.5) if idx is None else (idx[0] / LATTICE, idx[1] / LATTICE)
            rng = np.random.default_rng(7)  # the same draws at every point
            mean = np.array([1.0 + self.slope * k, 2.0 + self.slope * t])
            u = rng.random((len(self.level_ids), self.reps, 2))
            out.append(stats.poisson.ppf(u, mean).astype(np.int64))
        return np.stack(out)


def test_identifiability_rule_flags_a_posterior_close_to_the_prior_only():
    levels = [f"l{i}" for i in range(6)]
    rng = np.random.default_rng(3)
    s = FitSettings(sim_reps=40, starts=1, popsize=2, maxiter=2)

    def observed(runs: int) -> Observed:
        y = rng.poisson([1.0 + 12 * 0.3, 2.0 + 12 * 0.7], size=(len(levels), runs, 2))
        return Observed("x", {lv: y[i] for i, lv in enumerate(levels)})

    # counts that carry K and T, 30 runs per level: a narrow posterior, no line
    rich = observed(30)
    res = fit_observed(rich, CountBank(levels, 40, 12.0), s)
    assert abs(res.uncertainty["k"]["posterior_mean"] - 0.3) < 0.1
    ident = identifiability(res, rich)
    assert ident["not_identified"] == [] and ident["message"] is None
    # counts that do not move with the parameters: the posterior is the prior, both flagged
    poor = observed(1)
    res = fit_observed(poor, CountBank(levels, 40, 0.0), s)
    assert res.uncertainty["k"]["sd"] == pytest.approx(PRIOR_SD, abs=1e-9)
    ident = identifiability(res, poor)
    assert ident["not_identified"] == ["k", "threshold"]
    assert "K (SD 0.287 vs prior 0.287, 95 % 0.05..0.95)" in ident["message"]
    # the rule's two arms, each on its own
    assert not_identified({"sd": 0.8 * PRIOR_SD, "ci95": [0.45, 0.55]})
    assert not_identified({"sd": 0.1, "ci95": [0.15, 0.85]})  # 8 of 10 cells
    assert not not_identified({"sd": 0.1, "ci95": [0.15, 0.75]})  # 7 cells, SD small
