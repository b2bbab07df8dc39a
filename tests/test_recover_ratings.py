"""Recovery with ratings: true mappings, a study's trial levels, the whole pipeline (small)."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.analysis.fit.optimise import FitSettings
from soclab.analysis.recover.ratings import RATING_PARAMS, shift_of, study_levels, true_mapping
from soclab.analysis.recover.run import run_recovery
from soclab.levels.format import parse_level
from soclab.levels.registry import PAPER_LEVELS


def test_a_true_mappings_shift_is_read_back_from_its_cut_points():
    for unit in ([0.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.9, 0.2, 0.8]):
        m = true_mapping(np.array(unit))
        lo, hi = RATING_PARAMS["shift"]
        assert shift_of(m) == pytest.approx(lo + unit[2] * (hi - lo))
        assert np.all(np.diff(m.cuts) > 0) and len(m.cuts) == 6
    # shift 0 is the model's default mapping round(1 + 6 j): j = 0.5 rates 4 most likely
    m = true_mapping(np.array([0.5, 1.0, 0.5]))
    assert m.categories[np.argmax(m.proba(np.array([0.5]))[0])] == 4


def test_the_factorial_protocol_is_its_distinct_trial_levels_with_their_text():
    import tomllib

    ids, texts, bases = study_levels("factorial")
    # 6 levels x 2 drift x 3 noise, but drift off changes nothing on level b (no drift zone)
    assert len(ids) == 33 and set(texts) == set(ids) == set(bases)
    assert sorted(set(bases.values())) == sorted(PAPER_LEVELS)
    assert all(lv.startswith(f"{bases[lv]}-") for lv in ids)
    for lv in ids[:5]:
        assert parse_level(tomllib.loads(texts[lv]), lv).id == lv


@pytest.mark.slow
def test_recovery_with_ratings_reports_r_for_k_threshold_and_the_mapping(tmp_path):
    study = tmp_path / "tiny.toml"
    study.write_text(
        '[study]\nid = "tiny"\n[[blocks]]\nname = "m"\nlevels = ["c"]\n'
        'factors = { input_noise = ["none", "strong"] }\n'
        # the first 8 s of level c (into its stochastic drift): ratings that vary, at a
        # fraction of the cost
        'set = { "level.time_limit" = 8.0 }\n'
        "probes = { level = false, after_trial = true }\n"
    )
    s = FitSettings(sim_reps=2, starts=1, popsize=2, maxiter=2, stats="counts+ratings")
    doc = run_recovery(
        3,
        [4],
        n_baseline=0,
        settings=s,
        study=str(study),
        precompute=False,
        out_dir=tmp_path,
        workers=1,
    )
    e = doc["by_reps"][0]
    assert doc["study"] == str(study) and len(doc["levels"]) == 2
    assert set(e["ratings_recovery"]) == set(RATING_PARAMS)
    assert all(v["n"] == 3 for v in e["ratings_recovery"].values())
    row = e["participants"][0]
    assert {"true_w_peak", "w_peak", "true_slope", "slope", "true_shift", "shift"} <= set(row)
    assert (tmp_path / "recovery_reps4.png").exists()
