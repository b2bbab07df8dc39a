"""``soclab simulate --study --db``: the model's study trials in the database, replayable."""

from __future__ import annotations

import json

from soclab.cli.main import main
from soclab.data import read
from soclab.levels.study import END_OF_TRIAL, expand, load_study

STUDY = """
[study]
id = "rec"
master_seed = 3
[[blocks]]
name = "b"
levels = ["e", "f"]
factors = { drift = ["on", "off"] }
order = "random"
probes = { level = false, at_y = [400], after_trial = true }
"""


def test_simulated_study_trials_are_recorded_with_conditions_and_replay(tmp_path, capsys):
    path = tmp_path / "rec.toml"
    path.write_text(STUDY)
    db = f"sqlite:///{tmp_path / 'sim.sqlite'}"
    argv = ["--db", db, "simulate", "--study", str(path), "--k", "0.3", "--threshold", "0.6"]
    assert main([*argv, "--participant", "P031", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    trials = expand(load_study(path), "P031")
    assert len(doc["recorded_run_ids"]) == len(trials) == 4
    sess = read.sessions(db)
    assert len(sess) == 1
    s = sess.iloc[0]
    assert s["participant_kind"] == "model" and s["mode"] == "sim" and s["master_seed"] == 3
    assert s["model_params"]["k"] == 0.3 and s["config"]["study"]["participant"] == "P031"
    assert set(s["config"]["level_files"]) == {t.level.id for t in trials}
    runs = read.runs(db)
    assert list(runs["seed"]) == [t.seed for t in trials]
    assert list(runs["level_id"]) == [t.level.id for t in trials]
    probes = read.probes(db=db)
    for (_, run), t, row in zip(runs.iterrows(), trials, doc["trials"], strict=True):
        assert run["summary"]["study"]["conditions"] == dict(t.conditions)
        assert (
            run["summary"]["study"]["trial"] == t.index
            and run["summary"]["crashes"] == row["crashes"]
        )
        asked = probes[probes["run_id"] == run["id"]]
        assert list(asked["rating"]) == [p["rating"] for p in row["probes"]]
        assert list(asked["respondent"]) == ["model"] * len(asked)
        assert list(asked["probe"]) == ["at_400", END_OF_TRIAL]
        assert main(["--db", db, "replay", str(int(run["id"])), "--json"]) == 0
        capsys.readouterr()
    # a second simulated participant with the same parameters is a second session
    assert main([*argv, "--participant", "P032"]) == 0
    assert "recorded runs 5..8 (one model session)" in capsys.readouterr().out
    sess = read.sessions(db)
    assert [c["study"]["participant"] for c in sess["config"]] == ["P031", "P032"]
    read.dispose()


def test_a_bad_database_fails_before_the_simulation(tmp_path, capsys):
    bad = "postgresql+psycopg://nobody@127.0.0.1:1/none"
    assert (
        main(["--db", bad, "simulate", "--study", "factorial", "--k", "0.5", "--threshold", "0.5"])
        == 2
    )
    err = capsys.readouterr().err
    assert "127.0.0.1" in err and err.count("\n") == 1
