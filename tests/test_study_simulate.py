"""``soclab simulate --study``: the model meets a participant's trials and seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest
from soclab.cli.main import main
from soclab.levels.study import expand, load_study
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate
from soclab.model.study_run import simulate_trials


def test_simulate_study_json_meets_the_participants_trials(capsys, tmp_path) -> None:
    study = tmp_path / "s.toml"
    study.write_text(
        '[study]\nid = "s"\n[[blocks]]\nname = "b"\nlevels = ["c", "e"]\n'
        'factors = { input_noise = ["none", "strong"] }\norder = "random"\n'
        "probes = { level = true, after_trial = true }\n"
    )
    argv = ["simulate", "--study", str(study), "--k", "0.3", "--threshold", "0.6"]
    argv += ["--participant", "P004"]
    assert main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    trials = expand(load_study(study), "P004")
    assert doc["params"]["k"] == 0.3 and doc["params"]["threshold"] == 0.6
    assert [r["seed"] for r in doc["trials"]] == [t.seed for t in trials]
    assert [r["level_hash"] for r in doc["trials"]] == [t.level_hash for t in trials]
    assert [r["conditions"] for r in doc["trials"]] == [dict(t.conditions) for t in trials]
    for r in doc["trials"]:
        assert [p["name"] for p in r["probes"]][-1] == "end_of_trial"
        assert 1 <= r["probes"][-1]["rating"] <= 7
    # each trial's run is the one the model has alone on that level with that seed
    t = trials[2]
    alone = simulate(t.level, ModelParams.full(k=0.3, threshold=0.6), [t.seed])
    row = doc["trials"][2]
    assert row["crashes"] == int(alone.crashes[0])
    assert row["mean_ll_soc"] == pytest.approx(float(alone.mean_ll_soc[0]), abs=0, rel=1e-15)
    assert [p["rating"] for p in row["probes"]] == [p["rating"] for p in alone.probes[0]]
    # the text form names the study and every trial
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.startswith("s: 4 trials as participant P004") and text.count("input_noise=") == 4


def test_batched_trials_equal_single_runs() -> None:
    trials = [t for t in expand(load_study("factorial"), "P002") if t.base_level[0] in "cd"][:6]
    params = ModelParams.full(k=0.5, threshold=0.5)
    batched = simulate_trials(trials + trials[:2], params)  # repeated levels share a batch
    for run in batched[:3]:
        alone = simulate(run.trial.level, params, [run.trial.seed])
        assert run.row()["mean_ll_soc"] == float(alone.mean_ll_soc[0])
        assert run.row()["crashes"] == int(alone.crashes[0])
    assert batched[0].row() == batched[6].row()
    assert np.isfinite([r.row()["mean_hl_soc"] for r in batched]).all()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--study", "nope.toml", "--k", "0.5"], "study file not found"),
        (["--study", "paper", "--level", "a"], "exactly one of --level"),
        (["--k", "0.5"], "exactly one of --level"),
        (["--study", "paper", "--baseline", "--k", "0.2"], "--baseline has no K"),
        (["--study", "paper", "--participant", "P1", "--session", "-1"], "--session must be"),
        (["--study", "paper", "--participant", "Jane Doe"], "pseudonymous"),
    ],
)
def test_bad_study_options_exit_2(argv, message, capsys) -> None:
    # option values are refused while parsing (SystemExit), option combinations by the
    # handler (return value): both are exit status 2 with one line
    try:
        status = main(["simulate", *argv])
    except SystemExit as exc:
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_the_old_spelling_of_k_and_threshold_names_the_new_one(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--study", "paper", "--params", "0.5,0.5"])
    assert info.value.code == 2
    assert "--params '0.5,0.5': use --k K --threshold T" in capsys.readouterr().err
