"""``soclab play --study``: a study's trials through the participant app, recorded and replayable."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.experiment.session import run_session
from soclab.experiment.session_setup import PlayOptions
from soclab.levels.study import END_OF_TRIAL, expand, load_study

from tests.cliout import problem_text
from tests.levelkit import STUDY_LEVEL as LEVEL


def write_study(tmp, body: str) -> str:
    """Two short levels (2.8 s each) beside a study file using them; returns its path."""
    for i, ox in enumerate((400, 330)):
        (tmp / f"lv{i}.toml").write_text(LEVEL.format(id=f"tiny_{i}", ox=ox))
    path = tmp / "study.toml"
    path.write_text(body)
    return str(path)


#: 2 levels x drift on/off, random order, a rating after each trial; a second block
#: keeps the level's own probe, adds one at y=200 and is cut off by a time limit.
STUDY = """
[study]
id = "mini"
master_seed = 11
[[blocks]]
name = "main"
levels = ["lv0.toml", "lv1.toml"]
factors = { drift = ["on", "off"] }
order = "random"
probes = { level = false, after_trial = true }
[[blocks]]
name = "cut"
levels = ["lv1.toml"]
factors = { input_noise = ["strong"] }
set = { "level.time_limit" = 1.5 }
probes = { level = true, at_y = [200], after_trial = true }
"""


def options(tmp, code: str, study: str, **kw) -> PlayOptions:
    base = dict(
        participant=code,
        db=f"sqlite:///{tmp / 'play.sqlite'}",
        pilot=True,
        agent="bot",
        practice=False,
        break_seconds=0,
        study=study,
        paced=False,
    )
    return PlayOptions(**(base | kw))


def replay_ok(db: str, run_id: int) -> bool:
    return main(["--db", db, "replay", str(run_id), "--json"]) == 0


def test_bot_plays_a_study_with_its_order_seeds_conditions_and_probes(tmp_path, capsys):
    path = write_study(tmp_path, STUDY)
    opts = options(tmp_path, "P012", path)
    assert run_session(opts) == 0
    trials = expand(load_study(path), "P012")
    sess = read.sessions(opts.db).iloc[0]
    runs = read.runs(opts.db)
    probes = read.probes(db=opts.db)
    # the study's trials in the study's order, with the seeds simulate --study meets
    assert list(sess["level_order"]) == [t.level.id for t in trials]
    assert list(runs["seed"]) == [t.seed for t in trials] and sess["master_seed"] == 11
    assert list(runs["level_hash"]) == [t.level_hash for t in trials]
    assert set(sess["config"]["level_files"]) == {t.level.id for t in trials}
    assert [x["seed"] for x in sess["config"]["study"]["trials"]] == [t.seed for t in trials]
    for (_, run), t in zip(runs.iterrows(), trials, strict=True):
        study = run["summary"]["study"]
        assert study["id"] == "mini" and study["trial"] == t.index and study["block"] == t.block
        assert study["conditions"] == dict(t.conditions) and study["base_level"] == t.base_level
        asked = probes[probes["run_id"] == run["id"]]
        if t.block == "main":  # the level's own probe is dropped: one rating, at the end
            assert list(asked["probe"]) == [END_OF_TRIAL]
            assert (
                asked["tick"].iloc[0] == run["summary"]["ticks"]
                and not run["summary"]["time_limit"]
            )
        else:  # cut off at 1.5 s (90 ticks) before the level's end: still asked at the end
            assert run["summary"]["time_limit"] and run["summary"]["ticks"] == 90
            assert list(asked["probe"]) == ["at_200", "mid", END_OF_TRIAL]
            assert asked["tick"].iloc[-1] == 90
        assert asked["rating"].between(1, 7).all()
        assert replay_ok(opts.db, int(run["id"]))  # the stored level text rebuilds it exactly
    capsys.readouterr()
    read.dispose()


def test_the_model_through_the_app_plays_a_study_as_simulate_study_does(tmp_path):
    """Same trials, seeds, steering and probe answers as model.study_run (soclab simulate --study)."""
    from soclab.model.params import ModelParams
    from soclab.model.study_run import simulate_trials

    path = write_study(tmp_path, STUDY)
    opts = options(tmp_path, "M012", path, agent="model", model_k=0.4, model_threshold=0.6)
    assert run_session(opts) == 0
    trials = expand(load_study(path), "M012")
    alone = simulate_trials(trials, ModelParams.full(k=0.4, threshold=0.6), record_frames=True)
    sess = read.sessions(opts.db).iloc[0]
    assert sess["participant_kind"] == "model" and sess["model_params"]["threshold"] == 0.6
    probes = read.probes(db=opts.db)
    for (_, run), tr in zip(read.runs(opts.db).iterrows(), alone, strict=True):
        frames = read.frames(int(run["id"]), db=opts.db)
        n = int(tr.result.ticks[tr.i])
        assert len(frames) == n and run["seed"] == tr.trial.seed
        assert np.array_equal(frames["input"].to_numpy(), tr.result.frames["input"][:n, tr.i])
        asked = probes[probes["run_id"] == run["id"]]
        expected = [(p["tick"], p["name"], p["rating"]) for p in tr.row()["probes"]]
        if tr.trial.block == "cut":
            # cut off by its time limit: both ask the end-of-trial question at its last tick
            assert expected[-1][:2] == (n, END_OF_TRIAL)
        assert list(zip(asked["tick"], asked["probe"], asked["rating"], strict=True)) == expected
        assert set(asked["respondent"]) == {"model"} and asked["hl_soc"].notna().all()
    read.dispose()


def test_an_interrupted_study_session_resumes_at_its_first_unfinished_trial(tmp_path, monkeypatch):
    from soclab.experiment.app import App
    from soclab.experiment.screens import QuitSession

    path = write_study(tmp_path, STUDY)
    opts = options(tmp_path, "P013", path, practice=True)
    played = App.play_level
    calls = []

    def quit_in_third(self, level, run_id, seed, label, end_probe="level_end"):
        calls.append(level.id)
        if len(calls) == 3:
            raise QuitSession("experimenter stopped")
        return played(self, level, run_id, seed, label, end_probe)

    monkeypatch.setattr(App, "play_level", quit_in_third)
    assert run_session(opts) == 3
    monkeypatch.setattr(App, "play_level", played)
    # the study file changes meanwhile: the session keeps the trials it planned
    (tmp_path / "study.toml").write_text(STUDY.replace("master_seed = 11", "master_seed = 12"))
    assert run_session(opts) == 0
    runs = read.runs(opts.db)
    sess = read.sessions(opts.db).iloc[0]
    assert list(read.sessions(opts.db)["status"]) == ["completed"]
    trials = expand(load_study(write_study(tmp_path, STUDY)), "P013")
    order = ["practice", *(t.level.id for t in trials)]
    assert list(sess["level_order"]) == order
    done = runs[runs["status"] == "completed"]
    assert list(done["order"]) == list(range(len(order)))
    assert list(done["seed"])[1:] == [t.seed for t in trials]
    assert done["seed"].iloc[0] not in {t.seed for t in trials}  # the practice's own seed
    aborted = runs[runs["status"] == "aborted"]
    assert list(aborted["order"]) == [2] and aborted["summary"].iloc[0]["study"]["trial"] == 1
    assert done["summary"].iloc[0]["study"] == {"id": "mini", "practice": True}
    read.dispose()


def test_resuming_with_or_without_the_study_is_checked(tmp_path, monkeypatch):
    from soclab.experiment.app import App
    from soclab.experiment.screens import QuitSession

    path = write_study(tmp_path, STUDY)
    opts = options(tmp_path, "P014", path)

    def quit_now(self, *a, **k):
        raise QuitSession("stop")

    monkeypatch.setattr(App, "play_level", quit_now)
    assert run_session(opts) == 3
    with pytest.raises(BadInput, match="is a session of study 'mini'; resume it with --study"):
        run_session(options(tmp_path, "P014", None, levels=[str(tmp_path / "lv0.toml")]))
    other = tmp_path / "other.toml"
    other.write_text(STUDY.replace('id = "mini"', 'id = "other"'))
    with pytest.raises(BadInput, match="not of 'other'"):
        run_session(options(tmp_path, "P014", str(other)))
    read.dispose()


@pytest.mark.parametrize(
    ("extra", "expect"),
    [
        (["--levels", "a"], "--levels: a study file names its own levels"),
        (["--probe-every", "5"], "--probe-every 5: a study file places its own probes"),
        (["--scale", "0-100"], "--scale 0-100: study factorial asks on its own scale 1-7"),
        (["--agent", "keyboard", "--fast"], "--fast: only simulated participants"),
    ],
)
def test_study_options_that_conflict_exit_2_with_one_line(tmp_path, capsys, extra, expect):
    db = f"sqlite:///{tmp_path / 'x.sqlite'}"
    argv = ["--db", db, "play", "--participant", "P001", "--agent", "bot", "--study", "factorial"]
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err
    assert expect in err and problem_text(err).count("\n") == 1
    assert not (tmp_path / "x.sqlite").exists() or len(read.sessions(db)) == 0
    read.dispose()


@pytest.mark.slow
def test_fast_play_records_the_same_ticks_as_paced_play(tmp_path):
    """--fast drops the 60 Hz pacing only: the bot's frames and ratings are the same.

    One level with the drift on and off (two trials; the paced one plays in real time)."""
    main_block = STUDY.split('[[blocks]]\nname = "cut"')[0]
    path = write_study(tmp_path, main_block.replace('["lv0.toml", "lv1.toml"]', '["lv0.toml"]'))
    out = {}
    for paced in (True, False):
        opts = options(tmp_path / str(paced), "P015", path, paced=paced)
        (tmp_path / str(paced)).mkdir()
        opts.db = f"sqlite:///{tmp_path / str(paced) / 'p.sqlite'}"
        assert run_session(opts) == 0
        runs = read.runs(opts.db)
        out[paced] = (
            [read.frames(int(r), db=opts.db).drop(columns=["run_id"]) for r in runs["id"]],
            list(read.probes(db=opts.db)["rating"]),
            [s["paced"] for s in runs["summary"]],
        )
        read.dispose()
    assert out[True][2] == [True] * 2 and out[False][2] == [False] * 2
    assert out[True][1] == out[False][1]
    for a, b in zip(out[True][0], out[False][0], strict=True):
        assert a.equals(b)


@pytest.mark.slow
def test_the_bot_completes_the_bundled_factorial_study_and_every_trial_replays(tmp_path, capsys):
    """All 36 trials of the bundled study, each cut to its first second (60 ticks).

    The cut copy differs from the bundled file only by the block's time limit, so it has
    the same trials (levels, conditions, order and seeds) as the bundled study.
    """
    from soclab.levels.study import STUDIES_DIR

    text = (STUDIES_DIR / "factorial.toml").read_text(encoding="utf-8")
    cut = tmp_path / "factorial.toml"
    cut.write_text(
        text.replace("repetitions = 1\n", 'repetitions = 1\nset = { "level.time_limit" = 1.0 }\n')
    )
    bundled, trials = expand(load_study("factorial"), "B021"), expand(load_study(cut), "B021")
    assert [(t.base_level, t.conditions, t.seed) for t in trials] == [
        (t.base_level, t.conditions, t.seed) for t in bundled
    ]
    db = f"sqlite:///{tmp_path / 'factorial.sqlite'}"
    argv = ["--db", db, "play", "--participant", "B021", "--pilot", "--agent", "bot"]
    argv += ["--study", str(cut), "--fast", "--no-practice", "--break-seconds", "0"]
    assert main(argv) == 0
    runs = read.runs(db)
    assert len(runs) == 36 and set(runs["status"]) == {"completed"}
    assert list(runs["seed"]) == [t.seed for t in trials]
    assert all(s["time_limit"] and s["ticks"] == 60 for s in runs["summary"])
    cells = {tuple(sorted(s["study"]["conditions"].items())) + (s["study"]["base_level"],)
             for s in runs["summary"]}  # fmt: skip
    assert len(cells) == 36
    probes = read.probes(db=db)
    assert list(probes["probe"]) == [END_OF_TRIAL] * 36 and probes["rating"].between(1, 7).all()
    for rid in runs["id"]:
        assert replay_ok(db, int(rid))
    capsys.readouterr()
    read.dispose()
