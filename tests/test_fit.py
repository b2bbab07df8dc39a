"""Fit: synthetic likelihood, common random numbers, recovery of known parameters, CLI, Dask."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats
from soclab.analysis.fit.bank import (
    DRIFT_SD_FLOOR,
    LATTICE,
    Observed,
    SimBank,
    crn_seeds,
)
from soclab.analysis.fit.likelihood import drift_loglik, smooth_grid, synthetic_loglik
from soclab.analysis.fit.optimise import FitSettings, fit_observed
from soclab.analysis.fit.synthetic import participant_seeds, synthetic_batch, synthetic_observed
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.recorder import Recorder
from soclab.experiment.model_recording import record_simulation
from soclab.levels.registry import load_level
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate

FAST = FitSettings(sim_reps=4, starts=1, popsize=3, maxiter=3)


def test_synthetic_likelihood_is_poisson_for_a_deterministic_simulator_and_nb_otherwise():
    obs = Observed("x", {"a": np.array([[0, 3], [1, 5]])})
    det = np.tile(np.array([0, 4]), (1, 1, 6, 1))  # (M=1, L=1, R=6, S=2): no variance
    ll = synthetic_loglik(obs, ["a"], det)[0]
    mu0 = 0.5 / 6  # the mean floor for a count never simulated
    want = stats.poisson.logpmf([0, 1], mu0).sum() + stats.poisson.logpmf([3, 5], 4).sum()
    assert ll == pytest.approx(want)
    noisy = np.zeros((1, 1, 6, 2), dtype=int)
    noisy[0, 0, :, 1] = [0, 2, 4, 6, 8, 10]
    mu, v = 5.0, np.var([0, 2, 4, 6, 8, 10], ddof=1)
    ll = synthetic_loglik(obs, ["a"], noisy)[0]
    want = (
        stats.poisson.logpmf([0, 1], mu0).sum()
        + stats.nbinom.logpmf([3, 5], mu**2 / (v - mu), mu / v).sum()
    )
    assert ll == pytest.approx(want)


def test_common_random_numbers_same_seeds_for_every_candidate():
    assert crn_seeds("c_cone_stochastic", 3, 1) == crn_seeds("c_cone_stochastic", 3, 1)
    assert crn_seeds("c_cone_stochastic", 3, 1) != crn_seeds("c_cone_stochastic", 3, 2)
    assert not set(crn_seeds("f_unmarked_light_long", 5, 1)) & set(
        participant_seeds("p", "f_unmarked_light_long", 5, 1)
    )
    a = SimBank(["c_cone_stochastic"], 3, 1)
    b = SimBank(["c_cone_stochastic"], 3, 1)
    pts = [(8, 20), (30, 36), None]
    sa = a.stats(pts)
    np.testing.assert_array_equal(sa, b.stats(list(reversed(pts)))[::-1])  # order/batch invariant
    runs = a.n_simulated_runs
    np.testing.assert_array_equal(a.stats(pts[:1]), sa[:1])
    assert a.n_simulated_runs == runs  # cached, not re-simulated
    # the stored counts are the shared measures of those very seeds
    level = load_level("c_cone_stochastic")
    res = simulate(
        level,
        ModelParams.full(k=8 / LATTICE, threshold=20 / LATTICE),
        a.seeds["c_cone_stochastic"],
        record_frames=True,
    )
    from soclab.analysis.measures import count_strategy_changes

    # (at the measure's default 10 ms steps, as the participants' counts)
    np.testing.assert_array_equal(
        sa[0, 0, :, 1],
        count_strategy_changes(res.frames["input"].T, step_s=0.01, lengths=res.ticks),
    )
    # the drift excursions of the same runs are cached alongside, batch-invariant too
    from soclab.analysis.fit.run_stats import run_drift

    np.testing.assert_array_equal(a.drift(pts[:1])[0, 0], run_drift(res, level))
    np.testing.assert_array_equal(a.drift(pts), b.drift(pts))
    assert a.n_simulated_runs == runs


def test_drift_likelihood_is_gaussian_by_moments_with_an_sd_floor():
    obs = Observed("x", {"a": np.zeros((3, 2), int)}, drift={"a": np.array([10.0, 12.0, np.nan])})
    sims = np.array([[[9.0, 11.0, 13.0, np.nan]], [[11.0, 11.0, 11.0, 11.0]]])  # (M=2, L=1, R=4)
    ll = drift_loglik(obs, ["a"], sims)
    want0 = stats.norm.logpdf([10.0, 12.0], 11.0, 2.0).sum()  # NaN runs left out, SD ddof 1
    want1 = stats.norm.logpdf([10.0, 12.0], 11.0, DRIFT_SD_FLOOR).sum()  # zero variance: floor
    np.testing.assert_allclose(ll, [want0, want1])
    assert drift_loglik(obs, ["b"], sims).tolist() == [0.0, 0.0]  # a level not observed
    nodrift = np.full((1, 1, 4), np.nan)  # e.g. a level without drift zone
    assert (
        drift_loglik(
            Observed("y", {"a": np.zeros((1, 2), int)}, drift={"a": np.array([np.nan])}),
            ["a"],
            nodrift,
        )[0]
        == 0.0
    )


def test_smooth_grid_is_a_renormalised_121_kernel_that_skips_empty_cells():
    v = np.zeros((3, 3))
    v[1, 1] = 16.0
    out = smooth_grid(v)
    # centre: weight 2*2 of 16 in a full 3x3 kernel (sum 16); corner: 1*1 of 9 (edges renormalised)
    assert out[1, 1] == pytest.approx(4.0) and out[0, 0] == pytest.approx(16 / 9)
    assert out[0, 1] == pytest.approx(2 * 16 / 12)
    const = np.full((4, 5, 2), 3.0)  # a constant stays constant, trailing axes untouched
    np.testing.assert_allclose(smooth_grid(const), const)
    w = np.ones((3, 3))
    w[0, 0] = 0.0  # a cell without simulated values does not count, whatever it holds
    v2 = np.ones((3, 3))
    v2[0, 0] = 1e9
    np.testing.assert_allclose(smooth_grid(v2, w), np.ones((3, 3)))
    lonely = np.zeros((3, 3))
    assert np.isnan(smooth_grid(np.ones((3, 3)), lonely)).all()


def test_drift_excursion_is_smaller_with_a_higher_k():
    """The statistic carries K: measured on d (20 seeds per K): 19.1 +- 0.9 px at K = 0.1,
    16.7 +- 1.0 px at K = 0.9 (threshold 0.5); K >= 0.5 are alike (docs/recovery/fit-statistics.md)."""
    from soclab.analysis.fit.run_stats import run_drift

    level = load_level("d_unmarked_medium_long")
    seeds = list(range(1000, 1020))
    out = {}
    for k in (0.1, 0.9):
        res = simulate(
            level, ModelParams.full(k=k, threshold=0.5), seeds, record_frames=True, max_ticks=400
        )
        out[k] = run_drift(res, level)
    assert np.isfinite(out[0.1]).all() and np.isfinite(out[0.9]).all()
    assert out[0.1].mean() - out[0.9].mean() > 1.5
    assert stats.ttest_ind(out[0.1], out[0.9], equal_var=False).pvalue < 1e-6


@pytest.mark.slow
def test_known_parameters_are_recovered_within_what_the_data_identify():
    """Synthetic participants with known, non-default parameters are fitted.

    Five runs on three levels are far fewer than identify a point (docs/recovery: r >= 0.8
    for both parameters needs about 10 runs per paper level), so the stated check is what
    such data do identify: each true value lies inside its reported 95 % interval (on
    the grid of cell midpoints, so widened by half a cell, 0.05, as below), the
    threshold's interval is narrower than the prior lattice's 0.9 (with the changes at
    10 ms steps measured 0.45-0.95 for threshold 0.8, 0.05-0.25 for 0.3: the truth at
    the edge of the upper cell), K's stays wide (sd > 0.1), and the full model explains
    the counts better than the baseline.

    With ``stats="counts+drift"`` (the drift excursion, docs/recovery/fit-statistics.md)
    the data identify K: its posterior is narrow (sd < 0.1) and, where the counts alone
    leave K wide (sd > 0.1), at least twice as narrow (measured sd 0.067 / 0.021 / 0.031
    against 0.070 / 0.219 / 0.165 for true K 0.1 / 0.3 / 0.7: a K of 0.1 crashes in d in
    most runs, which the counts already show), and its 95 % interval (grid cell
    midpoints, so widened by half a cell, 0.05) holds the truth.
    """
    levels = ["c_cone_stochastic", "d_unmarked_medium_long", "f_unmarked_light_long"]
    bank = SimBank(levels, 6, 3)
    # participant "p", 5 runs per level, seed 9, at each true point: one batch per level
    # (agents are batch-invariant, so each is the synthetic_observed of that point alone)
    truths = [(0.1, 0.5), (0.3, 0.8), (0.7, 0.3)]
    batch = synthetic_batch(
        ["p"] * 3, [ModelParams.full(k=k, threshold=t) for k, t in truths], levels, 5, 9
    )
    participant = dict(zip(truths, batch, strict=True))
    # the intervals come from the grid posterior, which the search does not change: one
    # generation of differential evolution finds the best point the checks need
    s = FitSettings(sim_reps=6, starts=1, popsize=2, maxiter=1, seed=3)
    counts_fits = {}
    for k, threshold in ((0.3, 0.8), (0.7, 0.3)):
        res = fit_observed(participant[k, threshold], bank, s)
        counts_fits[k, threshold] = res
        lo, hi = res.uncertainty["threshold"]["ci95"]
        assert lo - 0.05 - 1e-9 <= threshold <= hi + 0.05 + 1e-9, (threshold, lo, hi)
        assert hi - lo < 0.9, (threshold, lo, hi)
        ci = res.uncertainty["k"]["ci95"]
        assert ci[0] <= k <= ci[1] and res.uncertainty["k"]["sd"] > 0.1
        assert res.aic == pytest.approx(4 - 2 * res.loglik) and res.baseline_aic == pytest.approx(
            -2 * res.baseline_loglik
        )
        assert len(res.starts) == 1 and res.n_simulated_runs > 0
        assert res.loglik > res.baseline_loglik  # the full model explains them better
    sd = FitSettings(sim_reps=6, starts=1, popsize=2, maxiter=1, seed=3, stats="counts+drift")
    for k, threshold in truths:
        obs = participant[k, threshold]
        # the same participant as above: its counts-only fit is that one
        counts_only = counts_fits.get((k, threshold)) or fit_observed(obs, bank, s)
        res = fit_observed(obs, bank, sd)  # the same bank: the drift is cached with the counts
        ci = res.uncertainty["k"]["ci95"]  # on the grid of cell midpoints: +- half a cell
        assert ci[0] - 0.05 <= k <= ci[1] + 0.05, (k, ci)
        sd_k, sd_counts = res.uncertainty["k"]["sd"], counts_only.uncertainty["k"]["sd"]
        assert sd_k < 0.1 and (sd_counts <= 0.1 or sd_k < 0.5 * sd_counts), (k, sd_k, sd_counts)
        assert res.n_drift_values == 15  # one zone on each level, 5 runs
        assert res.bic == pytest.approx(2 * np.log(res.n_counts + 15) - 2 * res.loglik)


@pytest.mark.slow
def test_fit_cli_stores_full_and_baseline_rows(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'f.sqlite'}"
    from soclab.analysis.fit.io import observed_from_db
    from soclab.analysis.fit.run_stats import run_drift

    params = ModelParams.full(k=0.3, threshold=0.95)
    sim_drift = {}
    with Recorder(db) as rec:
        for lv in ("f", "d"):
            level = load_level(lv)
            res = simulate(level, params, [1, 2], record_frames=True, record_internals=True)
            record_simulation(rec, level, res)
            sim_drift[level.id] = run_drift(res, level)
    # the drift excursion from the stored frames is the one of the simulation's arrays
    obs = observed_from_db("model-full-k30-t95", db)
    assert set(obs.drift) == set(sim_drift)
    for lv, want in sim_drift.items():
        np.testing.assert_allclose(obs.drift[lv], want)
    code = main(
        [
            "--db",
            db,
            "fit",
            "model-full-k30-t95",
            "--sim-reps",
            "3",
            "--starts",
            "1",
            "--popsize",
            "2",
            "--maxiter",
            "1",
            "--workers",
            "1",
            "--stats",
            "counts+drift",
            "--json",
        ]
    )
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["stats"] == "counts+drift" and doc["n_drift_values"] == 4
    assert (
        set(doc["level_ids"]) == {"f_unmarked_light_long", "d_unmarked_medium_long"}
        and doc["n_counts"] == 8
    )
    fits = read.fits(db)
    assert list(fits["model_variant"]) == ["full", "baseline"]
    row = fits.iloc[0]
    assert row["params"]["k"] == doc["k"] and row["n_simulations"] == doc["n_simulated_runs"] > 0
    assert row["software_version"] and row["aic"] == pytest.approx(doc["aic"])
    read.dispose()


def test_fit_bad_input(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'e.sqlite'}"
    with Recorder(db):
        pass
    assert main(["--db", db, "fit", "P404", "--workers", "1"]) == 2
    assert "P404" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--db", db, "fit", "P404", "--sim-reps", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["--db", db, "fit", "P404", "--stats", "drift"])
    assert exc.value.code == 2
    with pytest.raises(BadInput):
        FitSettings(stats="drift").validated()
    read.dispose()


@pytest.mark.slow
def test_dask_localcluster_and_local_processes_give_the_same_fit():
    """The executor does not change a fit: one level with a seeded disturbance (c), two
    CRN runs per candidate in tasks of 40 candidates (several tasks for the 2 workers),
    one generation of differential evolution; every number of the result agrees."""
    from soclab.analysis.scaleout import TaskRunner, map_tasks

    levels = ["c_cone_stochastic"]
    obs = synthetic_observed("d1", ModelParams.full(k=0.6, threshold=0.75), levels, 2, 5)
    settings = FitSettings(sim_reps=2, starts=1, popsize=2, maxiter=1)
    out = {}
    for name, sched, workers in (("serial", None, 1), ("dask", "local", 2)):
        with TaskRunner(sched, workers) as runner:
            bank = SimBank(levels, 2, 1, runner, chunk=40)
            out[name] = fit_observed(obs, bank, settings)
            assert runner.backend == ("serial" if sched is None else "dask-localcluster")
    a, b = out["serial"], out["dask"]
    assert (a.k, a.threshold, a.loglik, a.baseline_loglik) == (
        b.k,
        b.threshold,
        b.loglik,
        b.baseline_loglik,
    )
    assert a.uncertainty == b.uncertainty and a.starts == b.starts
    assert a.n_simulated_runs == b.n_simulated_runs > 100 * 2  # the grid and more
    assert map_tasks(abs, [-1, -2, 3], workers=2) == [1, 2, 3]
