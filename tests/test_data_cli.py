"""`soclab db init | upgrade | export` and how the database address is chosen."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest
from soclab.cli.data import add_parser, main
from soclab.data import read
from soclab.data.database import locate
from soclab.data.db import ENV_VAR, default_url
from soclab.data.migrate import head_revision
from soclab.data.recorder import Recorder

REPO = Path(__file__).resolve().parents[1]


def test_default_database_lives_under_the_working_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert locate(None).url == default_url() == f"sqlite:///{tmp_path}/data/soclab.sqlite"
    assert main(["db", "init"]) == 0
    assert (tmp_path / "data" / "soclab.sqlite").exists()
    assert head_revision() in capsys.readouterr().out
    with Recorder() as rec:  # the Recorder picks the same file
        rec.end_session(rec.start_session("P1", "human", "pilot", 1))
    read.dispose()


def test_env_var_and_db_options_choose_the_database(tmp_path, monkeypatch):
    env_db = tmp_path / "env.sqlite"
    top_db = tmp_path / "top.sqlite"
    sub_db = tmp_path / "sub.sqlite"
    monkeypatch.setenv(ENV_VAR, f"sqlite:///{env_db}")
    assert locate(None).url == f"sqlite:///{env_db}"
    assert main(["db", "init"]) == 0 and env_db.exists()
    assert main(["--db", str(top_db), "db", "init"]) == 0 and top_db.exists()
    assert main(["--db", str(top_db), "db", "upgrade", "--db", str(sub_db)]) == 0
    assert sub_db.exists()


def test_add_parser_plugs_into_a_cli_with_a_global_db_option(tmp_path):
    parser = argparse.ArgumentParser(prog="soclab")
    parser.add_argument("--db", default=None)
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["--db", "x.sqlite", "db", "export", "--format", "parquet"])
    assert (args.db, args.format, args.out) == ("x.sqlite", "parquet", "out/export")
    args = parser.parse_args(["--db", "x.sqlite", "db", "init", "--db", "y.sqlite"])
    assert args.db == "y.sqlite" and args.func.__name__ == "cmd_init"
    assert parser.parse_args(["db", "upgrade"]).db is None


def test_upgrade_and_export_from_the_command_line(db_url, tmp_path, capsys):
    assert main(["db", "upgrade", "--db", db_url]) == 0
    assert "upgraded empty ->" in capsys.readouterr().out
    assert main(["db", "upgrade", "--db", db_url]) == 0
    assert "already at revision" in capsys.readouterr().out
    with Recorder(db_url) as rec:
        sid = rec.start_session("P1", "human", "run", 1, level_order=["a"])
        rid = rec.start_run(sid, "a", "h", 1, 0)
        rec.record_frames(rid, tick=0, t=0.0, x=1.0, y=2.0, input=0, drift=0.0)
        rec.end_run(rid)
        rec.end_session(sid)
    out = tmp_path / "exp"
    assert main(["db", "export", "--db", db_url, "--format", "parquet", "--out", str(out)]) == 0
    assert (out / "frame.parquet").exists() and (out / "run_summary.parquet").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["db", "init", "--db", "nonsense"], "nonsense"),
        (["db", "export", "--db", "/nonexistent/x.sqlite"], "no such file"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, needle):
    res = subprocess.run(
        [sys.executable, "-m", "soclab.cli.data", *argv],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
