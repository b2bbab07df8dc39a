"""One run loop: the app's model agent stores exactly what ``soclab simulate --db`` stores."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from soclab.cli.main import main
from soclab.data import read
from soclab.experiment.rows import frame_row, model_frame_row
from soclab.levels.engine import Engine
from soclab.levels.format import parse_level
from soclab.model.agent import SoCAgent
from soclab.model.params import ModelParams
from soclab.model.run_loop import LevelRun, answer_probes, judgement_event

from tests.levelkit import STUDY_LEVEL as LEVEL

#: A block asking after each trial, and one cut short by its time limit with its
#: own probe, one more and the end-of-trial question: both probe scopes, both endings.
STUDY = """
[study]
id = "loop"
master_seed = 5
[[blocks]]
name = "main"
levels = ["lv0.toml", "lv1.toml"]
order = "fixed"
probes = { level = false, after_trial = true }
[[blocks]]
name = "cut"
levels = ["lv1.toml"]
set = { "level.time_limit" = 1.5 }
probes = { level = true, at_y = [200], after_trial = true }
"""

#: The event kinds a model run stores (the app logs more: keys, screens, timing).
MODEL_EVENTS = {"crash", "strategy_selected", "action_field_rebuilt", "probe_judgement"}


def _study(tmp) -> str:
    for i, ox in enumerate((400, 330)):
        (tmp / f"lv{i}.toml").write_text(LEVEL.format(id=f"loop_{i}", ox=ox))
    path = tmp / "study.toml"
    path.write_text(STUDY)
    return str(path)


def _rows(db: str) -> list[dict]:
    """Per run, what a model run stores: frames, model frames, model events, probe answers."""
    out = []
    events, probes = read.events(db=db), read.probes(db=db)
    for _, run in read.runs(db).iterrows():
        rid = int(run["id"])
        ev = events[(events["run_id"] == rid) & events["kind"].isin(MODEL_EVENTS)]
        pr = probes[probes["run_id"] == rid]
        keep = ["tick", "probe", "question", "scale", "rating", "respondent", "ll_soc", "hl_soc"]
        out.append(
            {
                "seed": int(run["seed"]),
                "level_hash": run["level_hash"],
                "frames": read.frames(rid, db=db).drop(columns="run_id"),
                "model_frames": read.model_frames(rid, db=db).drop(columns="run_id"),
                "events": sorted(
                    (int(t), k, json.dumps(p, sort_keys=True))
                    for t, k, p in zip(ev["tick"], ev["kind"], ev["payload"], strict=True)
                ),
                "probes": pr[keep].reset_index(drop=True),
            }
        )
    return out


@pytest.mark.slow
def test_the_apps_model_agent_stores_what_simulate_stores(tmp_path, capsys):
    path = _study(tmp_path)
    app_db = f"sqlite:///{tmp_path / 'app.sqlite'}"
    sim_db = f"sqlite:///{tmp_path / 'sim.sqlite'}"
    model = ["--k", "0.4", "--threshold", "0.6"]
    play = ["play", "--participant", "M021", "--pilot", "--agent", "model", "--study", path]
    play += ["--no-practice", "--break-seconds", "0", "--fast", *model]
    assert main(["--db", app_db, *play]) == 0
    sim = ["simulate", "--study", path, "--participant", "M021", *model, "--json"]
    assert main(["--db", sim_db, *sim]) == 0
    capsys.readouterr()
    app, alone = _rows(app_db), _rows(sim_db)
    read.dispose()
    assert len(app) == len(alone) == 3
    kinds = set()
    for a, s in zip(app, alone, strict=True):
        assert (a["seed"], a["level_hash"]) == (s["seed"], s["level_hash"])
        assert len(a["frames"]) > 0
        assert a["frames"].equals(s["frames"])
        assert a["model_frames"].equals(s["model_frames"])
        assert a["events"] == s["events"]
        assert a["probes"].equals(s["probes"])
        kinds |= {k for _, k, _ in a["events"]}
        assert len(a["model_frames"]) == len(a["frames"])
    # the comparison covers probe judgements of both scopes and the model's own events
    assert {"probe_judgement", "strategy_selected"} <= kinds
    scopes = {
        json.loads(p)["scope"] for a in app for _, k, p in a["events"] if k == "probe_judgement"
    }
    assert scopes == {"since_last", "trial"}


def test_a_level_run_without_a_model_is_the_engine_stepped_with_the_given_keys():
    level = parse_level(tomllib.loads(LEVEL.format(id="loop_0", ox=400)))
    keys = [1] * 40 + [-1] * 30 + [0] * 300
    run = LevelRun(level, [9])
    eng = Engine(level, 1)
    eng.reset([9])
    for u in keys:
        res = run.step([u])
        ref = eng.step([u])
        assert frame_row(res) == frame_row(ref)
        if run.retire():
            break
    assert bool(res.terminated[0]) and res.tick < len(keys)


def test_probe_answers_carry_their_judgement_event_and_scope():
    level = parse_level(tomllib.loads(LEVEL.format(id="loop_0", ox=400)))
    p = ModelParams.full(k=0.5, threshold=0.5)
    run = LevelRun(level, [1, 2], SoCAgent(level, p, [1, 2]))
    for _ in range(60):
        run.step(run.decide())
    asked = [(1, "level_end"), (0, "mid"), (1, "mid")]
    answers = answer_probes(run.agent, asked, run.res.tick, "1-7")
    # since-last questions first, each answer pointing back at what was asked
    assert [j for j, _ in answers] == [1, 2, 0]
    for j, ans in answers:
        assert ans["name"] == asked[j][1] and ans["tick"] == 60
        assert ans["scope"] == ("trial" if asked[j][1] == "level_end" else "since_last")
        assert 1 <= ans["rating"] <= 7 and 0 <= ans["judgement"] <= 1
        ev = judgement_event(ans)
        assert ev["kind"] == "probe_judgement" and ev["judgement"] == ans["judgement"]
    row = model_frame_row(run.agent.internals(), 1)
    assert np.isclose(row["ll_soc"], run.agent.scl.ll_soc[1])
