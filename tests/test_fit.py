"""Fit: synthetic likelihood, common random numbers, recovery of known parameters, CLI, Dask."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from analysis.fit import (
    LATTICE,
    FitSettings,
    Observed,
    SimBank,
    crn_seeds,
    fit_observed,
    participant_seeds,
    synthetic_loglik,
    synthetic_observed,
)
from data import read
from data.recorder import Recorder
from experiment.cli import main
from levels.registry import load_level
from model.agent import simulate
from model.params import ModelParams
from model.recording import record_simulation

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
    from analysis.measures import count_strategy_changes

    np.testing.assert_array_equal(
        sa[0, 0, :, 1], count_strategy_changes(res.frames["action"].T, lengths=res.ticks)
    )


@pytest.mark.slow
def test_known_parameters_are_recovered_within_what_the_data_identify():
    """Synthetic participants with known, non-default parameters are fitted.

    Tolerance (stated): the fitted CCL threshold lies within 0.2 of the true one and
    the true value is inside the reported 95 % interval. K has no measurable effect on
    crash and strategy-change counts (model/NOTES.md, "Sensorimotor noise"), so for K
    the honest check is that its 95 % interval holds the true value and is wide.
    """
    levels = ["c_cone_stochastic", "d_unmarked_medium_long", "f_unmarked_light_long"]
    bank = SimBank(levels, 6, 3)
    s = FitSettings(sim_reps=6, starts=2, popsize=4, maxiter=4, seed=3)
    for k, threshold in ((0.3, 0.8), (0.7, 0.3)):
        res = fit_observed(
            synthetic_observed("p", ModelParams.full(k=k, threshold=threshold), levels, 5, 9),
            bank,
            s,
        )
        assert abs(res.threshold - threshold) <= 0.2, (threshold, res.threshold)
        lo, hi = res.uncertainty["threshold"]["ci95"]
        assert lo <= threshold <= hi
        ci = res.uncertainty["k"]["ci95"]
        assert ci[0] <= k <= ci[1] and res.uncertainty["k"]["sd"] > 0.1
        assert res.aic == pytest.approx(4 - 2 * res.loglik) and res.baseline_aic == pytest.approx(
            -2 * res.baseline_loglik
        )
        assert len(res.starts) == 2 and res.n_simulated_runs > 0
        assert res.loglik > res.baseline_loglik  # the full model explains them better


@pytest.mark.slow
def test_fit_cli_stores_full_and_baseline_rows(tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'f.sqlite'}"
    params = ModelParams.full(k=0.3, threshold=0.95)
    with Recorder(db) as rec:
        for lv in ("f", "d"):
            level = load_level(lv)
            record_simulation(
                rec,
                level,
                simulate(level, params, [1, 2], record_frames=True, record_internals=True),
            )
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
            "2",
            "--workers",
            "1",
            "--json",
        ]
    )
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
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
    read.dispose()


@pytest.mark.slow
def test_dask_localcluster_and_local_processes_give_the_same_fit():
    from analysis.scaleout import TaskRunner, map_tasks

    levels = ["c_cone_stochastic", "f_unmarked_light_long"]
    obs = synthetic_observed("d1", ModelParams.full(k=0.6, threshold=0.75), levels, 2, 5)
    out = {}
    for name, sched, workers in (("serial", None, 1), ("dask", "local", 2)):
        with TaskRunner(sched, workers) as runner:
            bank = SimBank(levels, 3, 1, runner, chunk=40)
            out[name] = fit_observed(obs, bank, FAST)
            assert runner.backend == ("serial" if sched is None else "dask-localcluster")
    a, b = out["serial"], out["dask"]
    assert (a.k, a.threshold, a.loglik, a.baseline_loglik) == (
        b.k,
        b.threshold,
        b.loglik,
        b.baseline_loglik,
    )
    assert a.uncertainty == b.uncertainty and a.starts == b.starts
    assert map_tasks(abs, [-1, -2, 3], workers=2) == [1, 2, 3]
