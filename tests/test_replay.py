"""Replay: bit-exact re-simulation, tamper detection, level hash check, shadow, model-on-run, render."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from soclab.analysis.replay import recorded
from soclab.analysis.replay import shadow as replay_shadow
from soclab.analysis.replay import verify as replay
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.columns import frames_checksum
from soclab.data.recorder import Recorder
from soclab.experiment.bot import LookAheadBot
from soclab.experiment.model_recording import record_simulation
from soclab.levels.engine import Engine
from soclab.levels.format import load_level_file
from soclab.levels.registry import load_level
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate

from tests.cliout import problem_text
from tests.test_app import env, play_cmd, write_levels

REPO = Path(__file__).resolve().parents[1]


def record_bot_run(db: str, level_path: str, seed: int = 4242) -> int:
    """A participant run recorded the way the app records it: frames tick 1..T, run.seed."""
    level = load_level_file(level_path)
    eng = Engine(level, 1)
    obs = eng.reset([seed])
    bot = LookAheadBot(1, reaction_ticks=15, noise=0.02, seed=np.random.SeedSequence([seed, 2]))
    with Recorder(db) as rec:
        sid = rec.start_session(
            "P001", kind="human", mode="pilot", master_seed=1, level_order=[level.id]
        )
        rid = rec.start_run(
            sid, level_id=level.id, level_hash=level.content_hash, seed=seed, order=0
        )
        done = False
        while not done:
            u = int(bot.act(obs)[0])
            res = eng.step([u])
            obs = eng.observe()
            rec.record_frames(
                rid,
                tick=res.tick,
                t=res.t,
                x=float(res.x[0]),
                y=float(res.y[0]),
                input=u,
                drift=float(res.drift[0]),
                crash=bool(res.crash[0]),
                suspended=bool(res.suspended[0]),
            )
            if res.probe[0] >= 0:
                rec.record_probe(
                    rid, tick=res.tick, probe="soc", question="q", scale="1-7", rating=5
                )
            done = bool(res.terminated[0] or res.truncated[0])
        rec.end_run(rid, status="completed")
        rec.end_session(sid, status="completed")
    return rid


@pytest.fixture
def bot_run(tmp_path):
    db = f"sqlite:///{tmp_path / 'r.sqlite'}"
    level_path = write_levels(tmp_path, 1, length=900)[0]
    rid = record_bot_run(db, level_path)
    yield db, level_path, rid
    read.dispose()


def test_recorded_bot_run_resimulates_bit_exactly(bot_run):
    db, level_path, rid = bot_run
    run = recorded.load_run(rid, db)
    level = recorded.resolve_level(run, level_path)
    check = replay.verify_run(run, level)
    assert check.verified and check.complete
    assert check.checksum_recorded == check.checksum_replayed == frames_checksum(run.frames)
    assert run.n_ticks > 250 and (run.inputs != 0).any()


def test_tampered_input_row_is_named_by_tick(bot_run, capsys):
    db, level_path, rid = bot_run
    run = recorded.load_run(rid, db)
    tick = int(np.flatnonzero(run.inputs == 0)[40]) + 1  # a tick the bot did not steer
    read.dispose()
    path = db.removeprefix("sqlite:///")
    with sqlite3.connect(path) as con:
        con.execute("UPDATE frame SET input = 1 WHERE run_id = ? AND tick = ?", (rid, tick))
    run = recorded.load_run(rid, db)
    with pytest.raises(replay.ReplayMismatch) as exc:
        replay.verify_run(run, recorded.resolve_level(run, level_path))
    assert exc.value.tick == tick and exc.value.column == "x"
    assert f"tick {tick}" in str(exc.value) and "input logged at tick" in str(exc.value)
    assert main(["--db", db, "replay", str(rid), "--level", level_path]) == 1
    assert f"tick {tick}, column x" in capsys.readouterr().err


def test_level_hash_mismatch_names_both_hashes(bot_run, tmp_path):
    db, level_path, rid = bot_run
    run = recorded.load_run(rid, db)
    other = Path(level_path).read_text().replace("strength = 30", "strength = 31")
    changed = tmp_path / "changed.toml"
    changed.write_text(other)
    with pytest.raises(BadInput) as exc:
        recorded.resolve_level(run, changed)
    assert run.level_hash in str(exc.value) and load_level_file(changed).content_hash in str(
        exc.value
    )
    with pytest.raises(BadInput, match="not a bundled level"):
        recorded.resolve_level(run)
    with pytest.raises(BadInput, match="run 999 does not exist"):
        recorded.load_run(999, db)


def test_shadow_of_a_model_run_reproduces_its_soc(tmp_path):
    db = f"sqlite:///{tmp_path / 'm.sqlite'}"
    level = load_level("c")  # stochastic drift: the seed matters
    params = ModelParams.full(k=0.3, threshold=0.7)
    res = simulate(level, params, [77], record_frames=True, record_internals=True)
    with Recorder(db) as rec:
        (rid,) = record_simulation(rec, level, res)
    run = recorded.load_run(rid, db)
    assert replay.verify_run(run, recorded.resolve_level(run)).verified
    p, source = replay_shadow.shadow_params_for(run, db)
    assert p == params and "own" in source
    sh = replay_shadow.shadow_run(level, run.seed, run.inputs, p)
    mf = run.model_frames
    np.testing.assert_array_equal(sh.traces["ll_soc"], mf["ll_soc"].to_numpy())
    np.testing.assert_array_equal(sh.traces["hl_soc"], mf["hl_soc"].to_numpy())
    assert (sh.model_input == run.inputs).all()
    # the CLI stores it as a shadow model session linked to the run
    assert main(["--db", db, "replay", str(rid), "--shadow", "--json"]) == 0
    sess = read.sessions(db)
    shadow = sess[sess["participant_code"] == "shadow-full-k30-t70"].iloc[0]
    assert shadow["config"]["source_run_id"] == rid
    read.dispose()


def test_shadow_intention_is_the_imposed_input():
    level = load_level("a")
    inputs = np.zeros(400, dtype=np.int64)
    inputs[100:130] = -1  # the participant steers left where the model would not
    sh = replay_shadow.shadow_run(level, 5, inputs, ModelParams.full(k=0.5, threshold=0.5))
    assert (sh.frames["input"] == inputs[: sh.frames["input"].size]).all()
    assert (sh.model_input[100:130] != -1).any()  # its own choice differs...
    agent = replay_shadow.ShadowAgent(level, ModelParams.full(), [5])
    eng = Engine(level, 1)
    obs = eng.reset([5])
    agent.reset(obs)
    for u in inputs[:130]:
        agent.act(obs, imposed=np.array([u]))
        eng.step([int(u)])
        obs = eng.observe()
    # ...but the SCL's forward model predicts with the imposed key (its efference copy),
    # so 30 ticks of imposed steering are not mistaken for a 120 px/s drift
    assert agent.scl.efference_key[0] == inputs[129]
    assert abs(agent.scl.drift_estimate[0]) < 30


def test_model_on_run_and_render(bot_run, tmp_path, capsys):
    db, level_path, rid = bot_run
    out = tmp_path / "png"
    code = main(
        [
            "--db",
            db,
            "replay",
            str(rid),
            "--level",
            level_path,
            "--model",
            "--k",
            "0.4",
            "--threshold",
            "0.6",
            "--render",
            str(out),
            "--every",
            "60",
            "--json",
        ]
    )
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["replay"]["verified"]
    side = doc["model"]["side_by_side"]
    assert {"crashes", "strategy_changes"} <= set(side["participant"]) & set(side["model"])
    sess = read.sessions(db)
    model_sess = sess[sess["participant_code"] == "model-full-k40-t60"].iloc[0]
    assert model_sess["config"]["source_run_id"] == rid
    model_run = read.runs(db, session_id=int(model_sess["id"])).iloc[0]
    assert model_run["seed"] == recorded.load_run(rid, db).seed
    pngs = sorted(out.glob("frame_*.png"))
    assert len(pngs) == doc["render"]["png_frames"] >= 4 and list((out / "model").glob("*.png"))
    assert doc["render"]["video"] or "soclab[video]" in doc["render"]["video_note"]


def test_bad_replay_arguments_exit_2(bot_run, capsys):
    db, level_path, rid = bot_run
    assert main(["--db", db, "replay", "12345"]) == 2
    assert "run 12345" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--db", db, "replay", str(rid), "--model", "--threshold", "1.5"])
    assert exc.value.code == 2


@pytest.mark.slow
def test_bot_session_played_through_the_app_replays_bit_exactly(tmp_path):
    db = f"sqlite:///{tmp_path / 'app.sqlite'}"
    levels = write_levels(tmp_path, 1, length=700)
    # Unpaced: the recorded ticks are those of a paced session (test_study_play shows it).
    cmd = play_cmd(db, "P001", levels, "--fast")
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    rid = int(read.runs(db).iloc[0]["id"])
    # The session stored the level file's text: the replay needs no --level, even
    # after the file is gone.
    Path(levels[0]).unlink()
    proc = subprocess.run(
        [sys.executable, "-m", "soclab.cli.main", "--db", db, "replay", str(rid), "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env(),
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["replay"]["verified"] and doc["replay"]["n_ticks"] > 200
    assert doc["participant_kind"] == "bot"  # --agent bot is rehearsal data, not a person
    assert doc["replay"]["n_frames_recorded"] == doc["replay"]["n_ticks"]
    assert doc["replay"]["checksum_stored"] == doc["replay"]["checksum_replayed"]
    read.dispose()


def _sql(db: str, *stmts: str) -> None:
    read.dispose()
    with sqlite3.connect(db.removeprefix("sqlite:///")) as con:
        for s in stmts:
            con.execute(s)


def test_last_100_frames_deleted_fails_replay_naming_them(bot_run, capsys):
    db, level_path, rid = bot_run
    n = recorded.load_run(rid, db).n_ticks
    _sql(db, f"DELETE FROM frame WHERE run_id = {rid} AND tick > {n - 100}")
    code = main(["--db", db, "replay", str(rid), "--level", level_path])
    err = capsys.readouterr().err
    assert code == 1 and problem_text(err).count("\n") == 1
    assert f"100 of its {n} recorded frames are missing" in err
    assert f"ticks {n - 99}..{n} are missing at the end" in err


def test_truncation_of_a_run_without_stored_count_is_still_caught(bot_run):
    """Runs recorded before counts were stored: a completed run must reach the level's end."""
    db, level_path, rid = bot_run
    n = recorded.load_run(rid, db).n_ticks
    _sql(
        db,
        f"UPDATE run SET n_frames = NULL, frames_checksum = NULL WHERE id = {rid}",
        f"DELETE FROM frame WHERE run_id = {rid} AND tick > {n - 100}",
    )
    run = recorded.load_run(rid, db)
    with pytest.raises(replay.ReplayMismatch, match="before the level ends"):
        replay.verify_run(run, recorded.resolve_level(run, level_path))


def test_stored_checksum_disagreeing_fails_replay(bot_run, capsys):
    db, level_path, rid = bot_run
    _sql(db, f"UPDATE run SET frames_checksum = '{'0' * 64}' WHERE id = {rid}")
    assert main(["--db", db, "replay", str(rid), "--level", level_path]) == 1
    assert "its frames differ from those recorded" in capsys.readouterr().err
    _sql(db, f"UPDATE run SET n_frames = n_frames + 5 WHERE id = {rid}")
    assert main(["--db", db, "replay", str(rid), "--level", level_path]) == 1
    assert "5 of its" in capsys.readouterr().err


def test_render_without_a_video_writer_says_how_to_get_one(bot_run, tmp_path, monkeypatch):
    from soclab.analysis.replay import render as replay_render

    db, level_path, rid = bot_run
    monkeypatch.setattr(replay_render, "find_video_writer", lambda: None)
    run = recorded.load_run(rid, db)
    info = replay_render.render_run(
        recorded.resolve_level(run, level_path), run.frames, tmp_path / "r", every=60
    )
    assert info["video"] is None and 'pip install "soclab[video]"' in info["video_note"]
    assert info["png_frames"] == len(list((tmp_path / "r").glob("*.png"))) > 0


def test_render_writes_a_video_with_the_video_extra(bot_run, tmp_path):
    pytest.importorskip(
        "imageio_ffmpeg", reason="the optional extra soclab[video] is not installed"
    )
    from soclab.analysis.replay import render as replay_render

    db, level_path, rid = bot_run
    run = recorded.load_run(rid, db)
    info = replay_render.render_run(
        recorded.resolve_level(run, level_path), run.frames, tmp_path / "v", every=30
    )
    assert info["video"] and Path(info["video"]).stat().st_size > 1000
