"""Every database problem a user can cause is one clear BadInput line, before anyone plays."""

from __future__ import annotations

import contextlib
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.admin import init_database, upgrade_database
from soclab.data.db import make_engine, parse_url
from soclab.data.pgtest import free_port
from soclab.data.recorder import Recorder
from soclab.data.recorder_base import check
from sqlalchemy import text


def bad(call, *args, **kw) -> str:
    """Call, expect BadInput, return its message (which must be one line)."""
    with pytest.raises(BadInput) as info:
        call(*args, **kw)
    msg = str(info.value)
    assert msg and "\n" not in msg, f"not one line: {msg!r}"
    return msg


@pytest.mark.parametrize(
    "url, words",
    [
        ("not a url", ["not a url", "malformed"]),
        ("postgresql://me@db.example:port/x", ["db.example", "malformed"]),
        ("mysql://me@localhost/x", ["mysql", "not supported"]),
        ("postgresql+psycopg2://me@localhost/x", ["psycopg2", "psycopg 3"]),
        ("sqlite://", ["in-memory"]),
        ("sqlite:///:memory:", ["in-memory"]),
    ],
)
def test_malformed_urls(url, words):
    msg = bad(Recorder, url)
    for w in words:
        assert w in msg


def test_postgresql_urls_are_rewritten_to_psycopg():
    for url in ("postgresql://u@h:5/d", "postgres://u@h:5/d", "postgresql+psycopg://u@h:5/d"):
        assert parse_url(url).drivername == "postgresql+psycopg"


def test_unreachable_server():
    url = f"postgresql://postgres:secret@127.0.0.1:{free_port()}/soclab"
    t0 = time.monotonic()
    msg = bad(Recorder, url)
    assert "127.0.0.1" in msg and "unreachable" in msg
    assert "secret" not in msg, "the password must not be printed"
    assert time.monotonic() - t0 < 10
    bad(read.sessions, url)
    bad(init_database, url)


@pytest.mark.postgres
def test_missing_postgres_database_is_reported_and_init_creates_it(pg_admin_url):
    from soclab.data.pgtest import drop_database

    url = parse_url(pg_admin_url).set(database=f"soclab_missing_{os.getpid()}")
    url_s = url.render_as_string(hide_password=False)
    try:
        assert "does not exist" in bad(Recorder, url_s)
        _, before, after = init_database(url_s)
        assert before is None and after
        with Recorder(url_s) as rec:
            rec.end_session(rec.start_session("P1", "human", "run", 1))
    finally:
        read.dispose()
        drop_database(pg_admin_url, url_s)


def _stamp(url: str, revision: str) -> None:
    engine = make_engine(parse_url(url))
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = :r"), {"r": revision})
    engine.dispose()


def test_newer_schema_version(db_url):
    with Recorder(db_url):
        pass
    _stamp(db_url, "9999_from_the_future")
    for call in (Recorder, check, upgrade_database, init_database, read.sessions):
        msg = bad(call, db_url)
        assert "9999_from_the_future" in msg and "newer" in msg


def test_not_a_soclab_database(sqlite_url):
    path = Path(sqlite_url.removeprefix("sqlite:///"))
    path.parent.mkdir(parents=True)
    engine = make_engine(parse_url(sqlite_url))
    with engine.begin() as conn:
        conn.execute(text("CREATE TABLE frame (a int)"))
    engine.dispose()
    assert "not a soclab database" in bad(Recorder, sqlite_url)


def test_reading_a_missing_file_creates_nothing(tmp_path):
    url = f"sqlite:///{tmp_path / 'nope.sqlite'}"
    assert "no such file" in bad(read.sessions, url)
    assert not (tmp_path / "nope.sqlite").exists()


@contextlib.contextmanager
def tmpfs(where: Path, size: str) -> Iterator[Path]:
    """A small RAM file system mounted at ``where`` (needs root); skips otherwise."""
    where.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield where
    finally:
        read.dispose()
        subprocess.run(["umount", "-l", str(where)], check=False)


def make_read_only(path: Path) -> None:
    """Make a directory read-only, also for root (a read-only remount)."""
    if os.geteuid() == 0:
        subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)
    else:
        path.chmod(0o555)


@pytest.fixture
def ro_dir(tmp_path) -> Iterator[Path]:
    if os.geteuid() == 0:
        with tmpfs(tmp_path / "ro", "8m") as d:
            yield d
    else:
        d = tmp_path / "ro"
        d.mkdir()
        yield d
        d.chmod(0o755)


def test_read_only_directory_for_a_new_database(ro_dir):
    make_read_only(ro_dir)
    url = f"sqlite:///{ro_dir / 'data' / 'soclab.sqlite'}"
    msg = bad(Recorder, url, min_free_bytes=0)
    assert str(ro_dir) in msg and ("Read-only" in msg or "Permission" in msg)


def test_read_only_directory_with_an_existing_database(ro_dir):
    url = f"sqlite:///{ro_dir / 'soclab.sqlite'}"
    with Recorder(url, min_free_bytes=0):
        pass
    make_read_only(ro_dir)
    msg = bad(Recorder, url, min_free_bytes=0)
    assert "soclab.sqlite" in msg and ("writ" in msg or "read-only" in msg.lower())


def test_full_disk(tmp_path):
    with tmpfs(tmp_path / "full", "1m") as d:
        url = f"sqlite:///{d / 'soclab.sqlite'}"
        msg = bad(Recorder, url)  # refuses to start with almost no space left
        assert "disk full" in msg and str(d) in msg
        (d / "filler").write_bytes(b"\0" * (1024 * 1024 - 64 * 1024))
        msg = bad(Recorder, url, min_free_bytes=0)  # forced: the schema does not fit
        assert "disk full" in msg or "disk is full" in msg
