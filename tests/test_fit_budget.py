"""The simulation budget of a fit follows the base levels, not the number of study trials.

A study's trial levels (level × conditions) share their base level's ``sim_reps`` runs
per candidate in proportion to the participant's runs, and pool their dispersion, so a
participant of the factorial study costs what a participant with as many runs on the
paper levels costs (docs/design.md §7, "Simulation budget").
"""

from __future__ import annotations

import numpy as np
import pytest
from soclab.analysis.fit.bank import allocate_reps
from soclab.analysis.fit.bank_store import BankStore
from soclab.analysis.fit.io import open_bank
from soclab.analysis.fit.likelihood import count_moments, drift_moments, floor_reps
from soclab.analysis.fit.optimise import FitSettings, _grid_indices, fit_observed
from soclab.analysis.fit.synthetic import study_participant
from soclab.levels.registry import PAPER_LEVELS
from soclab.levels.study import expand, load_study
from soclab.model.params import ModelParams

from tests.levelkit import STUDY_LEVEL


def _session(study: str, code: str = "P001") -> tuple[dict[str, int], dict[str, str]]:
    runs: dict[str, int] = {}
    bases: dict[str, str] = {}
    for t in expand(load_study(study), code, session=0, master=0):
        runs[t.level.id] = runs.get(t.level.id, 0) + 1
        bases[t.level.id] = t.base_level
    return runs, bases


def test_a_factorial_session_costs_per_candidate_what_as_many_paper_runs_cost():
    runs, bases = _session("factorial")
    assert sum(runs.values()) == 36 and len(runs) == 33
    alloc = allocate_reps(runs, bases, 10)
    paper = allocate_reps(dict.fromkeys(PAPER_LEVELS, 6), {}, 10)
    assert paper == dict.fromkeys(PAPER_LEVELS, 10)
    # 60 simulated runs per candidate for both; R per trial level would be 330
    assert sum(alloc.values()) == sum(paper.values()) == 60
    for base in set(bases.values()):
        assert sum(n for lv, n in alloc.items() if bases[lv] == base) == 10
    assert min(alloc.values()) >= 1
    # level b has no drift zone: its three noise cells are played twice each (drift on
    # and off give one level) and get the larger shares
    b = [lv for lv in runs if bases[lv] == "b_obstacles_left_center"]
    assert [runs[lv] for lv in b] == [2, 2, 2] and sorted(alloc[lv] for lv in b) == [3, 3, 4]
    # the allotment depends on the levels and their runs, not on their order
    assert allocate_reps(dict(reversed(list(runs.items()))), bases, 10) == alloc
    # another participant of the study (another trial order) meets the same allotment
    assert allocate_reps(*_session("factorial", "P002"), 10) == alloc


def test_allotment_is_proportional_to_runs_and_leaves_a_level_of_its_own_at_r():
    base = dict.fromkeys(["x1", "x2", "x3"], "x")
    assert allocate_reps({"x1": 2, "x2": 1, "x3": 1}, base, 8) == {"x1": 4, "x2": 2, "x3": 2}
    # more trials than R: one run each (the budget grows to one run per trial)
    assert allocate_reps({"x1": 1, "x2": 1, "x3": 1}, base, 2) == {"x1": 1, "x2": 1, "x3": 1}
    # a level that is its own base keeps R whatever its runs (paper levels are unchanged)
    assert allocate_reps({"a": 1, "b": 40}, {}, 10) == {"a": 10, "b": 10}


def test_trials_of_a_base_level_pool_their_dispersion_and_a_lone_level_keeps_its_own():
    rng = np.random.default_rng(3)
    sims = rng.poisson(2.0, size=(2, 3, 4, 2)).astype(np.int64)
    reps = np.array([4, 3, 1])  # level 1 has 3 real runs, level 2 one (the rest padding)
    groups = np.array([0, 1, 1])
    mu, var = count_moments(sims, reps, groups)
    # the lone level: its own mean and variance, as without groups
    mu0, var0 = count_moments(sims[:, :1])
    np.testing.assert_array_equal(mu[:, 0], mu0[:, 0])
    np.testing.assert_array_equal(var[:, 0], var0[:, 0])
    # the two trials: own means over their real runs, one dispersion index by hand
    x1, x2 = sims[:, 1, :3].astype(float), sims[:, 2, :1].astype(float)
    np.testing.assert_allclose(mu[:, 1], x1.mean(axis=1))
    np.testing.assert_allclose(mu[:, 2], x2.mean(axis=1))
    phi = ((x1 - x1.mean(axis=1, keepdims=True)) ** 2).sum(axis=1) / (2 * x1.mean(axis=1))
    np.testing.assert_allclose(var[:, 1], phi * mu[:, 1])
    np.testing.assert_allclose(var[:, 2], phi * mu[:, 2])
    # the mean floor counts the runs of the whole base level
    assert floor_reps(reps, groups).tolist() == [4, 4, 4]
    # the drift SD is pooled over the finite values of the base's trials
    d = np.array([[[1.0, 3.0, np.nan], [2.0, np.nan, np.nan], [4.0, 8.0, 6.0]]])
    dmu, dsd, n = drift_moments(d, np.array([0, 0, 1]))
    assert dsd[0, 0] == dsd[0, 1] == pytest.approx(np.sqrt(2.0))  # ss 2 over 1 df
    assert dsd[0, 2] == pytest.approx(2.0) and dmu[0, 1] == 2.0 and n[0].tolist() == [2, 1, 3]


def _studies(tmp_path) -> tuple[str, str]:
    for name, ox in (("one", 350), ("two", 450)):
        (tmp_path / f"{name}.toml").write_text(STUDY_LEVEL.format(id=name, ox=ox))
    head = '[study]\nid = "{}"\n[[blocks]]\nname = "m"\nlevels = ["one.toml", "two.toml"]\n'
    tail = "probes = { level = false, after_trial = true }\n"
    factorial = tmp_path / "factorial.toml"
    factorial.write_text(
        head.format("small_factorial")
        + 'factors = { drift = ["on", "off"], input_noise = ["none", "weak", "strong"] }\n'
        + tail
    )
    plain = tmp_path / "plain.toml"
    plain.write_text(head.format("small_plain") + "repetitions = 6\n" + tail)
    return str(factorial), str(plain)


@pytest.mark.slow
def test_a_fit_on_study_trials_simulates_what_a_fit_on_their_base_levels_simulates(tmp_path):
    factorial, plain = _studies(tmp_path)
    params = ModelParams.full(k=0.3, threshold=0.7)
    trials = study_participant("f", params, factorial, "P001", 5)
    levels = study_participant("p", params, plain, "P001", 5)
    assert sum(trials.runs.values()) == sum(levels.runs.values()) == 12
    assert len(trials.level_ids) == 12 and len(levels.level_ids) == 2
    s = FitSettings(sim_reps=8, starts=1, popsize=2, maxiter=2)
    # the same candidates cost the same simulations: 2 base levels x 8 runs each, which
    # the 6 trials of a base level share as 2, 2, 1, 1, 1, 1
    grid = [*_grid_indices()[::25], None]
    banks = [open_bank(o, s, None, BankStore(None)) for o in (trials, levels)]
    for bank in banks:
        bank.ensure(grid)
    assert banks[0].n_simulated_runs == banks[1].n_simulated_runs == len(grid) * 16
    assert sorted(banks[0].rep_counts.tolist()) == [1] * 8 + [2] * 4
    # R runs per trial level would have cost six times as much
    assert len(trials.level_ids) * s.sim_reps == 6 * int(banks[0].rep_counts.sum())
    # a whole fit: every simulated run is one of its candidates' runs, nothing else
    for obs in (trials, levels):
        bank = open_bank(obs, s, None, BankStore(None))
        res = fit_observed(obs, bank, s)
        assert res.runs_per_candidate == 16
        assert res.n_simulated_runs == len(bank) * 16
        assert np.isfinite(res.loglik) and np.isfinite(res.baseline_loglik)
