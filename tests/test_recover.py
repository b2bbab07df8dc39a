"""Recovery: the statistics, the design, and a tiny end-to-end run through the fit pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.fit import FitSettings
from analysis.recover import design, recommend, recovery_stats, run_recovery


def test_recovery_statistics_by_hand():
    true = np.array([[0.1, 0.2], [0.5, 0.5], [0.9, 0.8], [0.3, 0.4]])
    est = true + np.array([[0.1, 0.0], [0.1, 0.0], [0.1, 0.0], [0.1, 0.0]])
    st = recovery_stats(true, est)
    assert st["k"]["r"] == pytest.approx(1.0) and st["k"]["bias"] == pytest.approx(0.1)
    assert st["k"]["rmse"] == pytest.approx(0.1) and st["threshold"]["rmse"] == 0
    flat = est.copy()
    flat[:, 1] = 0.5
    assert recovery_stats(true, flat)["threshold"]["r"] is None  # undefined, not faked
    assert not recommend([{"reps": 1, "recovery": recovery_stats(true, flat)}])["met"]
    assert recommend([{"reps": 2, "recovery": st}])["reps"] == 2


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
        settings=FitSettings(sim_reps=2, starts=1, popsize=2, maxiter=2),
        level_ids=["f_unmarked_light_long"],
        precompute=False,
        out_dir=tmp_path,
    )
    assert [e["reps"] for e in doc["by_reps"]] == [1, 2]
    for e in doc["by_reps"]:
        c = e["model_confusion"]
        assert sum(c["full"].values()) == 4 and sum(c["baseline"].values()) == 2
        assert len(e["participants"]) == 4 and (tmp_path / f"recovery_reps{e['reps']}.png").exists()
        assert set(e["recovery"]) == {"k", "threshold", "r_recovered_k_threshold"}
