"""Where a study's data live: one database whatever the folder, simulations apart, opened once.

* precedence ``--db`` > ``$SOCLAB_DB`` > project file ``soclab.toml`` (found upward) > default;
* ``play`` from a sub-folder writes to the study's database; without any database
  chosen it refuses with one line naming the file it would create;
* ``paper`` and ``simulate`` leave the participants' database untouched by default;
* every command names its database on stderr at its start (never in ``--json``);
* the address is parsed once per database a command opens;
* ``db runs`` filters by session, participant and kind.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.database import (
    PARTICIPANTS,
    SIM_ENV_VAR,
    SIMULATIONS,
    locate,
    open_database,
)
from soclab.data.db import ENV_VAR
from soclab.data.recorder import Recorder

LEVEL = """
[level]
id = "tiny_{i}"
length = 400
[walls]
left = [[250, 0], [250, 400]]
right = [[550, 0], [550, 400]]
"""


@pytest.fixture(autouse=True)
def _no_environment(monkeypatch):
    """No address from the environment unless a test sets one."""
    monkeypatch.delenv(ENV_VAR, raising=False)
    monkeypatch.delenv(SIM_ENV_VAR, raising=False)
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    yield
    read.dispose()


def _study(tmp_path: Path) -> Path:
    """A study folder with its project file (written by ``soclab db init``) and a sub-folder."""
    root = tmp_path / "study"
    (root / "scripts" / "deep").mkdir(parents=True)
    return root


def _level(tmp_path: Path) -> str:
    p = tmp_path / "tiny.toml"
    p.write_text(LEVEL.format(i=0))
    return str(p)


def _play(code: str, level: str, *extra: str) -> int:
    return main(
        [*extra, "play", "--participant", code, "--pilot", "--agent", "bot", "--fast"]
        + ["--levels", level, "--no-practice", "--break-seconds", "0"]
    )


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _counts(url: str) -> tuple[int, int]:
    n = (len(read.sessions(url)), len(read.runs(url)))
    read.dispose()
    return n


# ------------------------------------------------------------------ precedence
def test_precedence_is_db_then_environment_then_project_file_then_default(tmp_path, monkeypatch):
    root = _study(tmp_path)
    monkeypatch.chdir(root / "scripts" / "deep")
    default = locate()
    assert default.implicit and default.url == f"sqlite:///{root}/scripts/deep/data/soclab.sqlite"
    sim_default = locate(purpose=SIMULATIONS)
    assert sim_default.url == f"sqlite:///{root}/scripts/deep/data/soclab-sim.sqlite"

    (root / "soclab.toml").write_text(
        '[database]\nurl = "sqlite:///data/p.sqlite"\nsimulations = "sim/s.sqlite"\n'
    )
    by_file = locate()
    assert by_file.url == f"sqlite:///{root}/data/p.sqlite" and not by_file.implicit
    assert "soclab.toml" in by_file.source
    assert locate(purpose=SIMULATIONS).url == str(root / "sim" / "s.sqlite")

    monkeypatch.setenv(ENV_VAR, f"sqlite:///{tmp_path}/env.sqlite")
    monkeypatch.setenv(SIM_ENV_VAR, f"sqlite:///{tmp_path}/env-sim.sqlite")
    assert locate().url == f"sqlite:///{tmp_path}/env.sqlite"
    assert locate(purpose=SIMULATIONS).url == f"sqlite:///{tmp_path}/env-sim.sqlite"

    explicit = f"sqlite:///{tmp_path}/given.sqlite"
    assert locate(explicit).url == explicit == locate(explicit, purpose=SIMULATIONS).url


def test_the_simulations_database_sits_beside_the_participants_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(ENV_VAR, f"sqlite:///{tmp_path}/lab/pilot.sqlite")
    loc = locate(purpose=SIMULATIONS)
    assert loc.url == f"sqlite:///{tmp_path}/lab/pilot-sim.sqlite"
    assert "beside the participants' database" in loc.source


def test_a_bad_project_file_is_one_line_naming_file_key_and_value(tmp_path, monkeypatch, capsys):
    (tmp_path / "soclab.toml").write_text("[database]\nurl = 5\n")
    monkeypatch.chdir(tmp_path)
    assert main(["db", "sessions"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "soclab.toml" in err[0] and "url" in err[0] and "5" in err[0]
    (tmp_path / "soclab.toml").write_text('[database]\nadress = "x.sqlite"\n')
    with pytest.raises(BadInput, match="unknown key 'adress'"):
        locate()


# ------------------------------------------------------------------ one study database
def test_play_from_a_sub_folder_writes_to_the_study_database(tmp_path, monkeypatch, capsys):
    root = _study(tmp_path)
    level = _level(tmp_path)
    monkeypatch.chdir(root)
    assert main(["db", "init"]) == 0  # nothing chosen: writes soclab.toml naming data/
    assert (root / "soclab.toml").exists() and (root / "data" / "soclab.sqlite").exists()
    monkeypatch.chdir(root / "scripts" / "deep")
    assert _play("P001", level) == 0
    err = capsys.readouterr().err
    assert f"soclab: database: sqlite:///{root}/data/soclab.sqlite" in err
    assert not (root / "scripts" / "deep" / "data").exists(), "no second database"
    assert _counts(f"sqlite:///{root}/data/soclab.sqlite") == (1, 1)


def test_play_with_no_database_chosen_refuses_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert _play("P001", _level(tmp_path)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    would = f"{tmp_path}/data/soclab.sqlite"
    assert would in err[0] and "soclab db init" in err[0] and "--db" in err[0]
    assert not (tmp_path / "data").exists(), "nothing created"


# ------------------------------------------------------------------ simulations apart
def _participants_db(tmp_path: Path, monkeypatch) -> Path:
    """A study whose participants' database holds one session; returns its file."""
    monkeypatch.chdir(tmp_path)
    assert main(["db", "init"]) == 0
    path = tmp_path / "data" / "soclab.sqlite"
    with Recorder(f"sqlite:///{path}") as rec:
        sid = rec.start_session("P001", "human", "run", 1, level_order=["a"])
        rec.end_session(sid)
    return path


def test_simulate_leaves_the_participants_database_untouched(tmp_path, monkeypatch, capsys):
    people = _participants_db(tmp_path, monkeypatch)
    before = _digest(people)
    sims = tmp_path / "data" / "soclab-sim.sqlite"
    capsys.readouterr()
    assert main(["simulate", "--level", "a", "--seeds", "2", "--record", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["recorded_run_ids"] == [1, 2]  # stdout is the JSON alone
    assert f"soclab: database: sqlite:///{sims} (simulations' database" in err
    assert _digest(people) == before
    assert _counts(f"sqlite:///{sims}") == (1, 2)
    # the participants' database only when asked
    assert main(["simulate", "--level", "a", "--seeds", "1", "--into-participants-db"]) == 0
    assert _counts(f"sqlite:///{people}") == (2, 1)


@pytest.mark.slow
def test_paper_leaves_the_participants_database_untouched(tmp_path, monkeypatch, capsys):
    """``paper`` records in the simulations' database; with one noise setting its report
    rules on that setting alone."""
    import pandas as pd

    people = _participants_db(tmp_path, monkeypatch)
    before = _digest(people)
    args = ["paper", "--seeds", "1", "--noise", "off", "--workers", "1", "--no-progress"]
    args += ["--out", "pout"]
    assert main(args) == 0
    assert _digest(people) == before
    sims = f"sqlite:///{tmp_path / 'data' / 'soclab-sim.sqlite'}"
    n_sessions, n_runs = _counts(sims)
    assert n_sessions >= 10 and n_runs >= 60  # the grid: ten setups on six levels
    assert f"recorded in {sims}" in capsys.readouterr().out
    # one noise setting: a one-setting report, figures and tables
    out = tmp_path / "pout"
    report = (out / "report.md").read_text()
    assert "--noise off" in report and "| # | claim (paper §4.2) | Noise-free |" in report
    assert "Default noise" not in report and "results.png" not in report
    assert (out / "results-noise-free.png").exists() and not (out / "results.png").exists()
    cells = pd.read_csv(out / "cells.csv")
    assert set(cells["noise"]) == {"off"} and len(cells) == 60
    assert len(pd.read_csv(out / "k_effect.csv")) == 6 * 3


# ------------------------------------------------------------------ start line
def test_every_command_names_its_database_on_stderr_not_in_json(tmp_path, monkeypatch, capsys):
    people = _participants_db(tmp_path, monkeypatch)
    capsys.readouterr()
    for argv in (["db", "runs", "--json"], ["db", "sessions", "--json"]):
        assert main(argv) == 0
        out, err = capsys.readouterr()
        json.loads(out)
        assert err.splitlines()[0] == (
            f"soclab: database: sqlite:///{people} (participants' database, "
            f"from project file {tmp_path / 'soclab.toml'})"
        )
    assert main(["report", "--out", "rep", "--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)
    assert err.startswith(f"soclab: database: sqlite:///{people} (participants' database")


def test_the_password_is_masked_in_the_start_line(capsys):
    from soclab.cli.database import announce
    from soclab.data.database import Database, Location

    announce(
        Database.at(Location("postgresql://lab:s3cr3t@db.example/soclab", PARTICIPANTS, "--db"))
    )
    err = capsys.readouterr().err
    assert "s3cr3t" not in err and "lab:***@db.example" in err


# ------------------------------------------------------------------ parsed once
def test_the_address_is_parsed_once_per_database_a_command_opens(tmp_path, monkeypatch):
    from soclab.data import db as dbmod

    people = _participants_db(tmp_path, monkeypatch)
    calls: list[str] = []
    parse = dbmod.parse_url

    def counting(url: str):
        calls.append(url)
        return parse(url)

    monkeypatch.setattr(dbmod, "parse_url", counting)
    assert _play("P002", _level(tmp_path)) == 0  # recorder, reads, summary line
    assert calls == [f"sqlite:///{people}"]
    calls.clear()
    assert main(["db", "runs", "--participant", "P002"]) == 0
    assert len(calls) == 1
    calls.clear()
    assert main(["simulate", "--level", "a", "--seeds", "1", "--record"]) == 0
    assert calls == [f"sqlite:///{tmp_path / 'data' / 'soclab-sim.sqlite'}"]


def test_readers_and_the_recorder_take_the_database_object(tmp_path):
    db = open_database(f"sqlite:///{tmp_path / 'x.sqlite'}")
    with Recorder(db) as rec:
        assert rec.db is db and rec.engine is db.engine
        sid = rec.start_session("P001", "human", "run", 1, level_order=["a"])
        rec.end_session(sid)
    assert db.kind == "sqlite" and db.path == tmp_path / "x.sqlite"
    assert list(read.sessions(db)["participant_code"]) == ["P001"]
    with db.sessions() as orm:
        from soclab.data.schema import Session

        assert orm.get(Session, sid).status == "completed"


def test_cli_and_data_spell_the_purposes_alike():
    from soclab.cli import database as cli_database

    assert (cli_database.PARTICIPANTS, cli_database.SIMULATIONS) == (PARTICIPANTS, SIMULATIONS)


# ------------------------------------------------------------------ db runs filters
def test_db_runs_filters_by_session_participant_and_kind(tmp_path, monkeypatch, capsys):
    url = f"sqlite:///{tmp_path / 'f.sqlite'}"
    with Recorder(url) as rec:
        ids = {}
        for code, kind in (("P001", "human"), ("B001", "bot"), ("P002", "human")):
            sid = rec.start_session(code, kind, "run", 1, level_order=["a"])
            for order in range(2):
                rid = rec.start_run(sid, level_id="a", level_hash="h", seed=order, order=order)
                rec.end_run(rid, status="completed")
            rec.end_session(sid)
            ids[code] = sid
    capsys.readouterr()

    def runs(*extra: str) -> list[dict]:
        assert main(["--db", url, "db", "runs", "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)

    assert len(runs()) == 6
    assert {r["session"] for r in runs("--session", str(ids["B001"]))} == {ids["B001"]}
    assert {r["participant"] for r in runs("--participant", "P002")} == {"P002"}
    assert {r["kind"] for r in runs("--kind", "human")} == {"human"} and len(
        runs("--kind", "human")
    ) == 4
    assert runs("--kind", "human", "--session", str(ids["B001"])) == []
    assert main(["--db", url, "db", "runs", "--session", "99"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--session 99: no such session" in err[-1]
    with pytest.raises(SystemExit) as stop:
        main(["--db", url, "db", "runs", "--kind", "robot"])
    assert stop.value.code == 2 and "invalid choice: 'robot'" in capsys.readouterr().err


# ------------------------------------------------------------------ pilots left out
def _session(rec: Recorder, code: str, mode: str, crashes: int) -> None:
    import numpy as np

    sid = rec.start_session(code, "human", mode, 1, level_order=["a_x"])
    rid = rec.start_run(sid, level_id="a_x", level_hash="h", seed=0, order=0)
    t = np.arange(1, 11)
    crash = np.zeros(10, dtype=bool)
    crash[:crashes] = True
    rec.record_frames(
        rid, tick=t, t=t / 60, x=np.full(10, 400.0), y=t * 3.0, input=np.zeros(10, int),
        drift=np.zeros(10), crash=crash, suspended=False,
    )  # fmt: skip
    rec.end_run(rid, status="completed", summary={"crashes": crashes})
    rec.end_session(sid, status="completed")


def test_pilot_sessions_are_left_out_of_report_and_fit_unless_asked(tmp_path, capsys):
    from soclab.analysis.report.recorded import crash_table

    url = f"sqlite:///{tmp_path / 'pilot.sqlite'}"
    with Recorder(url) as rec:
        _session(rec, "P001", "run", 2)
        _session(rec, "P002", "pilot", 5)
        _session(rec, "P003", "pilot", 1)
    assert list(crash_table(url)["participant"]) == ["P001"]
    assert list(crash_table(url, include_pilot=True)["participant"]) == ["P001", "P002", "P003"]
    capsys.readouterr()
    for extra, n in (([], 1), (["--include-pilot"], 3)):
        out = str(tmp_path / f"rep{len(extra)}")
        assert main(["--db", url, "report", "--out", out, "--json", *extra]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["crashes"]["n_runs"] == n and doc["include_pilot"] == bool(extra)
    assert main(["--db", url, "fit", "P002", "--no-record"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "'P002' has only pilot sessions" in err[-1] and "--include-pilot" in err[-1]


def test_db_init_project_names_a_chosen_database_and_refuses_to_overwrite(
    tmp_path, monkeypatch, capsys
):
    from soclab.data import project

    root = _study(tmp_path)
    store = tmp_path / "store" / "lab.sqlite"
    monkeypatch.chdir(root)
    assert main(["db", "init", "--project", "--db", f"sqlite:///{store}"]) == 0
    found = project.load(root / "soclab.toml")
    assert found.url == f"sqlite:///{store}"
    assert found.simulations == f"sqlite:///{store.with_name('lab-sim.sqlite')}"
    monkeypatch.chdir(root / "scripts")
    capsys.readouterr()
    assert main(["db", "sessions"]) == 0
    assert f"soclab: database: sqlite:///{store} (participants' database, from project" in (
        capsys.readouterr().err
    )
    monkeypatch.chdir(root)
    other = tmp_path / "other.sqlite"
    assert main(["db", "init", "--project", "--db", f"sqlite:///{other}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "soclab.toml exists already" in err[-1] and not other.exists()
    pw = "postgresql://lab:s3cr3t@127.0.0.1:1/soclab"
    (root / "soclab.toml").unlink()
    assert main(["db", "init", "--project", "--db", pw]) == 2
    err = capsys.readouterr().err
    assert "would hold the password" in err and "s3cr3t" not in err
    assert not (root / "soclab.toml").exists()


@pytest.mark.slow
def test_a_shadow_replay_goes_to_the_simulations_and_report_still_pairs_it(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    assert main(["db", "init"]) == 0
    people = tmp_path / "data" / "soclab.sqlite"
    assert main(["play", "--participant", "B001", "--pilot", "--agent", "bot", "--fast",
                 "--levels", "a", "--no-practice", "--break-seconds", "0"]) == 0  # fmt: skip
    before = _digest(people)
    assert main(["replay", "1", "--shadow", "--json"]) == 0
    assert _digest(people) == before
    sims = f"sqlite:///{tmp_path / 'data' / 'soclab-sim.sqlite'}"
    shadow = read.sessions(sims)
    assert shadow["config"].iloc[0]["source_database"] == f"sqlite:///{people}"
    capsys.readouterr()
    argv = ["report", "--include", "bot", "--include-pilot", "--out", "rep", "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ratings"]["n_pairs"] > 0
