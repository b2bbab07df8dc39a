"""Integrity to the end: config edits are caught, dead sessions reported, ids range-checked,
read-only databases read, NUL refused before any backend sees it."""

from __future__ import annotations

import contextlib
import io
import shutil
import subprocess
from datetime import timedelta
from pathlib import Path

import pytest
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.db import make_engine, parse_url
from soclab.data.recorder import Recorder
from soclab.data.schema import Session, utcnow
from sqlalchemy import update

from tests.cliout import problem_text


def cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    read.dispose()
    return code, out.getvalue(), problem_text(err.getvalue())


def finished_session(url: str, code: str = "V01") -> int:
    with Recorder(url) as rec:
        sid = rec.start_session(
            code,
            "human",
            "run",
            5,
            config={"agent": "keyboard", "seeds": [1, 2]},
            level_order=["a"],
        )
        rid = rec.start_run(sid, "a", "h" * 64, 1, 0)
        rec.record_frames(rid, tick=1, t=1 / 60, x=1.0, y=1.0, input=0, drift=0.0)
        rec.end_run(rid)
        rec.end_session(sid)
    return sid


def edit(url: str, sid: int, **values) -> None:
    engine = make_engine(parse_url(url))
    with engine.begin() as conn:
        conn.execute(update(Session).where(Session.id == sid).values(**values))
    engine.dispose()


def test_verify_recomputes_the_config_hash(db_url):
    sid = finished_session(db_url)
    assert cli(["--db", db_url, "db", "verify", str(sid)])[0] == 0
    edit(db_url, sid, config={"agent": "bot", "seeds": [1, 2]})  # the digest does not cover it
    code, _, err = cli(["--db", db_url, "db", "verify", str(sid)])
    assert code == 1 and "its config (agent, seeds, conditions, master seed) differs" in err


@pytest.mark.parametrize("value", ["99999999999999999999999999", "9223372036854775808", "0"])
def test_verify_range_checks_the_id(sqlite_url, value):
    finished_session(sqlite_url)
    code, _, err = cli(["--db", sqlite_url, "db", "verify", value])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "does not exist" in lines[0], err


def test_check_reports_a_running_session_with_no_live_process(sqlite_url):
    sid = finished_session(sqlite_url)
    assert cli(["--db", sqlite_url, "db", "check"])[0] == 0
    old = utcnow() - timedelta(minutes=5)
    edit(sqlite_url, sid, status="running", heartbeat_at=old, ended_at=None)
    code, _, err = cli(["--db", sqlite_url, "db", "check"])
    assert code == 1 and f"session {sid} is marked running but nothing records it" in err, err
    assert "stale heartbeat" in err


def test_text_with_nul_is_refused_before_the_database(db_url):
    with Recorder(db_url) as rec:
        with pytest.raises(BadInput, match="NUL"):
            rec.start_session("V02", "human", "run", 1, config={"title": "a\x00b"})
        with pytest.raises(BadInput, match="NUL"):
            rec.start_session("V03", "human", "run", 1, level_order=["a\x00"])


@pytest.fixture
def read_only_db(tmp_path):
    """A database in a folder nobody may write, root included (chattr +i)."""
    if shutil.which("chattr") is None:
        pytest.skip("chattr not available")
    folder = tmp_path / "ro"
    url = f"sqlite:///{folder / 'soclab.sqlite'}"
    sid = finished_session(url)
    for leftover in folder.glob("soclab.sqlite-*"):
        leftover.unlink()
    res = subprocess.run(["chattr", "+i", str(folder / "soclab.sqlite"), str(folder)], check=False)
    if res.returncode != 0:
        pytest.skip("this file system cannot make a folder immutable")
    try:
        yield url, sid
    finally:
        subprocess.run(["chattr", "-i", str(folder), str(folder / "soclab.sqlite")], check=False)


def test_a_read_only_database_is_read_not_called_corrupt(read_only_db):
    url, sid = read_only_db
    code, _, err = cli(["--db", url, "db", "upgrade"])
    assert code == 2 and "not writable" in err and "corrupt" not in err, err
    code, out, err = cli(["--db", url, "db", "check"])
    assert code == 0 and ": ok (" in out, err
    code, out, err = cli(["--db", url, "db", "verify", str(sid)])
    assert code == 0, err
    assert "V01" in cli(["--db", url, "db", "sessions"])[1]
    assert not any(Path(parse_url(url).database).parent.glob("soclab.sqlite-*"))
