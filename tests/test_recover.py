"""Recovery: the statistics, the design, and a tiny end-to-end run through the fit pipeline."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.analysis.fit.optimise import FitSettings
from soclab.analysis.recover.run import design, run_recovery
from soclab.analysis.recover.stats import (
    across_replications,
    lowest_r_entries,
    recommend,
    recovery_stats,
)
from soclab.common.errors import BadInput


def test_recovery_statistics_by_hand():
    true = np.array([[0.1, 0.2], [0.5, 0.5], [0.9, 0.8], [0.3, 0.4]])
    est = true + np.array([[0.1, 0.0], [0.1, 0.0], [0.1, 0.0], [0.1, 0.0]])
    st = recovery_stats(true, est)
    assert st["k"]["r"] == pytest.approx(1.0) and st["k"]["bias"] == pytest.approx(0.1)
    assert st["k"]["rmse"] == pytest.approx(0.1) and st["threshold"]["rmse"] == 0
    flat = est.copy()
    flat[:, 1] = 0.5
    assert recovery_stats(true, flat)["threshold"]["r"] is None  # undefined, not faked
    bad = recovery_stats(true, flat)
    # the recommendation is sized by the posterior mean unless told otherwise
    entry = {"reps": 2, "recovery": bad, "recovery_posterior_mean": st}
    assert recommend([entry])["reps"] == 2 and recommend([entry])["met"]
    assert not recommend([entry], estimator="map")["met"]
    assert recommend([{"reps": 3, "recovery": st, "recovery_posterior_mean": bad}])["reps"] is None
    with pytest.raises(BadInput):
        recommend([entry], estimator="median")


def test_recovery_by_range_shows_where_a_parameter_is_recovered():
    # K recovered exactly below 0.4 and stuck at 0.6 above: one r hides it, the bins do not
    true = np.array([[0.1, 0.5], [0.3, 0.5], [0.5, 0.5], [0.7, 0.5], [0.9, 0.5], [1.0, 0.5]])
    est = true.copy()
    est[2:, 0] = 0.6
    bins = recovery_stats(true, est)["k"]["by_range"]
    assert [b["n"] for b in bins] == [1, 1, 1, 1, 2]  # the top bin holds 1.0 itself
    assert bins[0]["rmse"] == 0 and bins[1]["rmse"] == 0
    assert bins[2]["bias"] == pytest.approx(0.1) and bins[3]["bias"] == pytest.approx(-0.1)
    assert bins[4]["rmse"] == pytest.approx(np.sqrt((0.3**2 + 0.4**2) / 2))
    empty = recovery_stats(true[:2], est[:2])["k"]["by_range"]
    assert empty[4] == {"true_from": 0.8, "true_to": 1.0, "n": 0, "bias": None, "rmse": None}


def test_replications_size_the_protocol_by_the_lowest_r():
    def run(rk, rt):
        pair = {"k": rk, "threshold": rt}
        return {"by_reps": [{"reps": 10, "recovery": pair, "recovery_posterior_mean": pair}]}

    summary = across_replications([run(0.9, 0.95), run(0.79, 0.9), run(0.85, None)])
    k = summary[0]["recovery_posterior_mean"]["k"]
    assert (
        k["lowest"] == 0.79 and k["highest"] == 0.9 and k["mean"] == pytest.approx(0.8467, abs=1e-4)
    )
    t = summary[0]["recovery_posterior_mean"]["threshold"]
    assert t["lowest"] is None and t["all"] == [0.95, 0.9, None]  # an undefined r is never sized on
    assert not recommend(lowest_r_entries(summary))["met"]
    ok = across_replications([run(0.9, 0.95), run(0.81, 0.9)])
    assert recommend(lowest_r_entries(ok))["reps"] == 10


def test_design_is_seeded_and_space_filling():
    a, b = design(20, 3), design(20, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, design(20, 4))
    for j in range(2):  # Latin hypercube: one point per 1/n stratum on each axis
        assert sorted(np.floor(a[:, j] * 20).astype(int)) == list(range(20))


@pytest.mark.slow
def test_tiny_recovery_runs_end_to_end(tmp_path):
    doc = run_recovery(
        4,
        [1, 2],
        n_baseline=2,
        settings=FitSettings(sim_reps=2, starts=1, popsize=2, maxiter=1),
        level_ids=["f_unmarked_light_long"],
        precompute=False,
        out_dir=tmp_path,
        replications=2,
        workers=1,  # a pool's size does not change the fits (tests/test_fit.py)
    )
    assert [e["reps"] for e in doc["by_reps"]] == [1, 2]
    # each replication has new participants and new CRN seeds; the first is reported in full
    runs = doc["replication_runs"]
    assert [(r["fit_seed"], r["design_seed"]) for r in runs] == [(20210, 7), (20211, 8)]
    first = [{"k": e["recovery_posterior_mean"]["k"]["r"]} for e in doc["by_reps"]]
    assert [{"k": e["recovery_posterior_mean"]["k"]} for e in runs[0]["by_reps"]] == first
    for e in doc["across_replications"]:
        k = e["recovery_posterior_mean"]["k"]
        assert len(k["all"]) == 2
    assert doc["recommendation"]["basis"] == "lowest r of 2 replications"
    for e in doc["by_reps"]:
        c = e["model_confusion"]
        assert sum(c["full"].values()) == 4 and sum(c["baseline"].values()) == 2
        assert len(e["participants"]) == 4 and (tmp_path / f"recovery_reps{e['reps']}.png").exists()
        assert set(e["recovery"]) == {"k", "threshold", "r_recovered_k_threshold"}
        assert set(e["recovery_posterior_mean"]) == set(e["recovery"])
        for row in e["participants"]:  # the posterior mean is a weighted mean of grid midpoints
            assert 0.05 <= row["posterior_mean_k"] <= 0.95
            assert 0.05 <= row["posterior_mean_threshold"] <= 0.95


def test_recover_levels_option_names_a_bad_level(capsys):
    from soclab.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["recover", "--levels", "a,zz"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--levels" in err[-1] and "'zz'" in err[-1]
    with pytest.raises(SystemExit) as exc:
        main(["recover", "--levels", "a,a_cone_marked_light"])  # an alias and its id
    assert exc.value.code == 2
    assert "twice" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["recover", "--levels", "d,practice"])
    assert exc.value.code == 2
    assert "practice" in capsys.readouterr().err


@pytest.mark.slow
def test_a_second_recovery_reads_the_bank_and_a_changed_level_rebuilds_it(tmp_path):
    from soclab.analysis.fit.bank_store import BankStore

    def study(limit: float) -> str:
        path = tmp_path / f"study{limit}.toml"
        path.write_text(
            '[study]\nid = "tiny"\n[[blocks]]\nname = "m"\nlevels = ["c"]\n'
            'factors = { input_noise = ["none", "strong"] }\n'
            f'set = {{ "level.time_limit" = {limit} }}\n'
        )
        return str(path)

    store = BankStore(tmp_path / "bank")
    s = FitSettings(sim_reps=2, starts=1, popsize=2, maxiter=1)

    def recover(path: str) -> dict:
        return run_recovery(
            2, [2], n_baseline=1, settings=s, study=path, precompute=False, store=store, workers=1
        )

    first = recover(study(6.0))
    assert first["n_simulated_runs"] > 0 and first["bank"]["level_points_read"] == 0
    # the two trials of level c share its two runs per candidate
    assert first["bank"]["runs_per_candidate"] == 2
    again = recover(study(6.0))
    # the same protocol: every candidate read from the store, none simulated, same fits
    assert again["n_simulated_runs"] == 0
    assert again["bank"]["level_points_read"] == 2 * first["lattice_points_simulated"]
    assert again["by_reps"][0]["participants"] == first["by_reps"][0]["participants"]
    # a changed level (another time limit) has another key: simulated afresh
    changed = recover(study(6.5))
    assert changed["bank"]["level_points_read"] == 0 and changed["n_simulated_runs"] > 0
