"""``--stats counts+ratings``: the probe ratings as data of the fit (analysis/fit/ratings.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from soclab.analysis.fit.bank import Observed
from soclab.analysis.fit.ratings import (
    RatingData,
    RatingMapping,
    add_synthetic_ratings,
    profile_mapping,
    rating_inputs,
    ratings_loglik_of,
)
from soclab.analysis.ordinal import fit_mapping
from soclab.cli.main import main

TRUE = RatingMapping(0.5, 12.0, np.array([4.0, 6.5, 8.0, 9.5]), np.array([3, 4, 5, 6, 7]))


def _one_level(parts: np.ndarray, crashed: np.ndarray) -> Observed:
    """A participant with n runs of one level, one probe each, and their own answers' parts."""
    n = parts.shape[0]
    counts = np.stack([crashed.astype(np.int64), np.zeros(n, dtype=np.int64)], axis=1)
    return Observed("syn", {"lv": counts}, parts={"lv": parts[:, None, :]})


def test_with_the_runs_own_judgements_the_ratings_term_is_orderedmodels_likelihood():
    """R = 1 simulated run equal to the observed one: the profile is OrderedModel's fit."""
    rng = np.random.default_rng(3)
    j = rng.uniform(0.2, 0.9, 200)
    parts = np.stack([j, j], axis=1)  # worst == final: w_peak does not matter
    obs = add_synthetic_ratings(_one_level(parts, np.zeros(200, bool)), TRUE, rng)
    data = RatingData.from_observed(obs, ["lv"])
    assert data.ok and list(data.categories) == sorted(set(obs.ratings["lv"][:, 0].astype(int)))
    # the bank's view, (L=1, R=200 simulated runs, Q=1, 2): every rating meets all runs
    inputs = rating_inputs(data, parts[None, :, None, :], np.zeros((1, 200)))
    # each rating's own run as its only simulated one
    own = (parts[:, :1], parts[:, 1:], np.ones((200, 1)))
    ll, mapping, _ = profile_mapping(data, own)
    ref = fit_mapping(j, obs.ratings["lv"][:, 0])
    assert ref.ok
    assert mapping.slope == pytest.approx(ref.slope, rel=1e-3)
    assert np.allclose(mapping.cuts, ref.cuts, rtol=1e-3, atol=1e-3)
    assert ll == pytest.approx(ref.llf, abs=1e-4)
    # and the mixture over all 200 runs (no run matched to its rating) scores lower
    assert ratings_loglik_of(mapping, data, inputs) < ll


def test_the_peak_weight_is_recovered_from_ratings_that_follow_the_worst_moment():
    rng = np.random.default_rng(5)
    worst, final = rng.uniform(0.0, 0.9, 400), rng.uniform(0.5, 1.0, 400)
    truth = RatingMapping(0.8, 12.0, TRUE.cuts, TRUE.categories)
    parts = np.stack([worst, final], axis=1)
    obs = add_synthetic_ratings(_one_level(parts, np.zeros(400, bool)), truth, rng)
    data = RatingData.from_observed(obs, ["lv"])
    _, mapping, _ = profile_mapping(data, (worst[:, None], final[:, None], np.ones((400, 1))))
    assert mapping.w_peak == pytest.approx(0.8, abs=0.1)
    assert mapping.slope == pytest.approx(12.0, rel=0.3)


def test_simulated_answers_are_matched_to_the_participants_crash_outcome():
    # one level, R = 4 simulated runs: two crashed (low judgement), two did not
    parts = np.zeros((1, 4, 1, 2))
    parts[0, :, 0, :] = [[0.1, 0.1], [0.1, 0.1], [0.9, 0.9], [0.9, 0.9]]
    sim_crashes = np.array([[1, 2, 0, 0]])
    obs = Observed(
        "p", {"lv": np.array([[1, 0], [0, 0]])}, ratings={"lv": np.array([[3.0], [6.0]])}
    )
    data = RatingData.from_observed(obs, ["lv"])
    data_ok = RatingData(data.level_index, data.probe, data.y, data.crashed, data.categories)
    worst, _, weight = rating_inputs(data_ok, parts, sim_crashes)
    assert weight.tolist() == [[1, 1, 0, 0], [0, 0, 1, 1]]
    # no simulated run matches: all runs that answered count
    _, _, weight = rating_inputs(data_ok, parts, np.array([[1, 1, 1, 1]]))
    assert weight[1].tolist() == [1, 1, 1, 1]
    parts[0, 0, 0, :] = np.nan  # a run that never reached the probe does not count
    _, _, weight = rating_inputs(data_ok, parts, sim_crashes)
    assert weight[0].tolist() == [0, 1, 0, 0]


def test_too_few_or_constant_ratings_are_named_not_fitted():
    few = Observed("p", {"lv": np.zeros((3, 2), int)}, ratings={"lv": np.array([[5.0], [6], [4]])})
    assert "too few ratings" in RatingData.from_observed(few, ["lv"]).reason
    const = Observed("p", {"lv": np.zeros((9, 2), int)}, ratings={"lv": np.full((9, 1), 6.0)})
    assert "constant ratings" in RatingData.from_observed(const, ["lv"]).reason


STUDY = """
[study]
id = "tiny"
master_seed = 3
[[blocks]]
name = "main"
levels = ["b", "e"]
factors = { input_noise = ["none", "strong"] }
repetitions = 3
order = "random"
probes = { level = false, after_trial = true }
# the first 4 s of each level: a rating per trial all the same, at a tenth of the cost
set = { "level.time_limit" = 8.0 }
"""


@pytest.mark.slow
def test_fit_counts_and_ratings_of_a_simulated_participant_returns_k_threshold_and_mapping(
    tmp_path, capsys
):
    study = tmp_path / "tiny.toml"
    study.write_text(STUDY)
    db = f"sqlite:///{tmp_path / 'fit.sqlite'}"
    argv = [
        "simulate",
        "--study",
        str(study),
        "--k",
        "0.3",
        "--threshold",
        "0.6",
        "--participant",
        "S001",
    ]
    assert main([*argv, "--db", db, "--json"]) == 0
    capsys.readouterr()
    fast = [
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
    ]
    code = "model-full-k30-t60"
    assert main(["--db", db, "fit", code, "--stats", "counts+ratings", "--json", *fast]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert 0 <= doc["k"] <= 1 and 0 <= doc["threshold"] <= 1
    assert doc["n_ratings"] == 12 and len(doc["level_ids"]) == 4  # study trial levels
    assert all(lv.rsplit("-", 1)[1] for lv in doc["level_ids"])
    m = doc["ratings"]["mapping"]
    assert len(m["cuts"]) == len(m["categories"]) - 1 and np.all(np.diff(m["cuts"]) > 0)
    assert 0 <= m["w_peak"] <= 1
    w = doc["ratings"]["without_ratings"]
    assert doc["aic"] == pytest.approx(2 * (2 + 2 + len(m["cuts"])) - 2 * doc["loglik"])
    assert w["aic"] == pytest.approx(4 - 2 * w["loglik"]) and w["bic"] > 0
    # the fit was stored with the mapping (without --no-record)
    from soclab.data import read

    fits = read.fits(db)
    full = fits[fits["model_variant"] == "full"].iloc[-1]
    assert full["params"]["ratings"]["cuts"] == m["cuts"]
    # a participant without ratings cannot be fitted on them: one clear line
    assert main(["--db", db, "fit", "nobody", "--stats", "counts+ratings", *fast]) == 2
    read.dispose()
