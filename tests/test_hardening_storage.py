"""No session lost to a vanished database, and a rescue that cannot mix participants.

A SQLite file deleted under a running session is a storage fault at the next flush
or level end: a rescue file that holds every tick (read back from the vanished file),
one line, a non-zero exit, never "recorded in". ``db rescue`` then puts it into a
new database. A rescue file applied to the wrong database, or after the session was
resumed and completed, is refused and changes nothing.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.data import faults, read, writer
from soclab.data.db import parse_url
from soclab.data.faults import StorageFault
from soclab.data.recorder import Recorder
from soclab.data.rescue import restore
from sqlalchemy.exc import OperationalError

from tests.cliout import problem_text

REPO = Path(__file__).resolve().parents[1]


def delete_database(url: str) -> None:
    path = Path(parse_url(url).database)
    for suffix in ("", "-wal", "-shm"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(f"{path}{suffix}")


def frames(rec: Recorder, rid: int, first: int, last: int) -> None:
    for tick in range(first, last + 1):
        rec.record_frames(rid, tick=tick, t=tick / 60, x=400.0, y=float(tick), input=1, drift=0.5)


def cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    read.dispose()
    return code, out.getvalue(), problem_text(err.getvalue())


# ------------------------------------------------------------- a vanished database
def test_deleted_database_is_a_storage_fault_and_the_rescue_restores_every_tick(sqlite_url):
    rec = Recorder(sqlite_url, end_flush_s=2.0)
    sid = rec.start_session("D01", "human", "run", 7, level_order=["a", "b"])
    first = rec.start_run(sid, "a", "h" * 64, 11, 0)
    frames(rec, first, 1, 300)
    rec.record_probe(first, tick=200, probe="p1", question="q", scale="1-7", rating=4)
    rec.end_run(first, status="completed", summary={"crashes": 0})
    second = rec.start_run(sid, "b", "g" * 64, 12, 1)
    frames(rec, second, 1, 150)
    rec.flush()
    delete_database(sqlite_url)  # mid-level: 150 ticks stored in the file, more to come
    frames(rec, second, 151, 400)
    rec.record_event(second, 390, "crash", payload={"obstacle": 1})
    with pytest.raises(StorageFault) as info:
        rec.end_run(second, status="completed", summary={"crashes": 1})
    msg = str(info.value)
    assert "\n" not in msg and "was deleted" in msg and "soclab db rescue" in msg
    assert "nothing could be marked" in msg
    rec.close()
    path = info.value.rescue_file
    assert path is not None and path.is_file()
    assert not Path(parse_url(sqlite_url).database).exists()  # nothing made an empty file

    code, out, err = cli(["--db", sqlite_url, "db", "rescue", str(path)])
    assert code == 0, err
    runs = read.runs(sqlite_url).sort_values("order")
    assert runs["status"].tolist() == ["completed", "completed"]
    assert runs["n_frames"].tolist() == [300, 400]
    for rid, n in zip(runs["id"], (300, 400), strict=True):
        assert read.frames(int(rid), sqlite_url)["tick"].tolist() == list(range(1, n + 1))
    assert read.probes(int(runs["id"].iloc[0]), sqlite_url)["rating"].tolist() == [4]
    session = read.sessions(sqlite_url).iloc[0]
    assert session["status"] == "aborted" and session["participant_code"] == "D01"
    code, out, err = cli(["--db", sqlite_url, "db", "verify", str(int(session["id"]))])
    assert code == 0, err  # checksums and digest agree with every restored tick
    assert cli(["--db", sqlite_url, "db", "rescue", str(path)])[0] == 0  # idempotent
    assert len(read.frames(int(runs["id"].iloc[1]), sqlite_url)) == 400


def test_replaced_database_is_a_storage_fault(sqlite_url, tmp_path):
    rec = Recorder(sqlite_url, end_flush_s=2.0)
    sid = rec.start_session("D02", "human", "run", 7, level_order=["a"])
    rid = rec.start_run(sid, "a", "h" * 64, 11, 0)
    frames(rec, rid, 1, 60)
    rec.flush()
    db = Path(parse_url(sqlite_url).database)
    other = Recorder(f"sqlite:///{tmp_path / 'other.sqlite'}")
    other.close()
    os.replace(tmp_path / "other.sqlite", db)  # a backup restored over the live file
    frames(rec, rid, 61, 90)
    with pytest.raises(StorageFault, match="replaced by another file"):
        rec.end_run(rid)
    rec.close()


def poll(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.05)


@pytest.mark.slow
def test_play_with_its_database_deleted_exits_non_zero_with_a_rescue(tmp_path):
    """The command line: one line naming the rescue file, exit 1, never "recorded in"."""
    url = f"sqlite:///{tmp_path / 'db' / 'soclab.sqlite'}"
    env = os.environ | {"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    cmd = [sys.executable, "-m", "soclab.cli.main", "--db", url, "play"]
    cmd += ["--participant", "D01", "--agent", "bot", "--fast", "--levels", "a"]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:  # the practice level has started: its rows are being written
        lines.append(line)
        if "started: run 1" in line:
            break
    delete_database(url)
    out, err = proc.communicate(timeout=180)
    out = "".join(lines) + out
    assert proc.returncode == 1, (out, err)
    assert "recorded in" not in out + err
    errors = [ln for ln in err.splitlines() if ln.startswith("soclab: error:")]
    assert len(errors) == 1 and "was deleted" in errors[0] and "Traceback" not in err, err
    path = errors[0].split("saved in ")[1].split(" (restore")[0]
    code, _, err = cli(["--db", url, "db", "rescue", path])
    assert code == 0, err
    run = read.runs(url).iloc[0]
    ticks = read.frames(int(run["id"]), url)["tick"].tolist()
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) == run["n_frames"] > 0


# ------------------------------------------------------------- a rescue that cannot mix
def faulty_level_end(url: str, code: str, monkeypatch, n: int = 120) -> tuple[int, int, Path]:
    """A session whose second level cannot be stored (a full disk): its rescue file."""
    rec = Recorder(url, end_flush_s=1.0)
    sid = rec.start_session(code, "human", "run", 1, level_order=["a", "b", "c"])
    done = rec.start_run(sid, "a", "h" * 64, 1, 0)
    frames(rec, done, 1, n)
    rec.end_run(done)
    rid = rec.start_run(sid, "b", "g" * 64, 2, 1)
    frames(rec, rid, 1, n)
    rec.record_probe(rid, tick=60, probe="p1", question="q", scale="1-7", rating=6)

    def full(*_a, **_k):
        raise OperationalError("INSERT", {}, Exception("database or disk is full"))

    # the disk stays full: the end's wait and the writer's grace can only time out, so
    # short ones give the same fault (1 s and 2 s by default)
    rec.end_flush_s = 0.3
    with monkeypatch.context() as m:
        m.setattr(writer, "bulk_insert", full)
        m.setattr(faults, "FAULT_GRACE_S", 0.25)
        with pytest.raises(StorageFault) as info:
            rec.end_run(rid, status="completed", summary={"crashes": 0})
    rec.close()
    assert info.value.rescue_file is not None
    return sid, rid, info.value.rescue_file


def digest_and_runs(url: str) -> tuple[list, list]:
    s = read.sessions(url)[["id", "status", "digest"]].values.tolist()
    r = read.runs(url)[["id", "status", "n_frames", "frames_checksum"]].values.tolist()
    read.dispose()
    return s, r


def test_rescue_into_the_wrong_database_is_refused(tmp_path, monkeypatch):
    mine, other = f"sqlite:///{tmp_path / 'a.sqlite'}", f"sqlite:///{tmp_path / 'b.sqlite'}"
    _, _, path = faulty_level_end(mine, "X01", monkeypatch)
    rec = Recorder(other)  # another database with the same ids: T01's session 1, runs 1-3
    sid = rec.start_session("T01", "human", "run", 1, level_order=["a", "b", "c"])
    for i, lv in enumerate("abc"):
        rid = rec.start_run(sid, lv, "h" * 64, 1 + i, i)
        frames(rec, rid, 1, 30)
        rec.end_run(rid)
    rec.end_session(sid)
    rec.close()
    before = digest_and_runs(other)
    code, _, err = cli(["--db", other, "db", "rescue", str(path)])
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "is not in this database" in err and "nothing restored" in err
    assert digest_and_runs(other) == before
    assert len(read.events(db=other, session_id=sid).query("kind == 'probe'")) == 0


def test_rescue_of_a_tampered_identity_is_refused(sqlite_url, monkeypatch):
    _, _, path = faulty_level_end(sqlite_url, "X02", monkeypatch)
    doc = json.loads(path.read_text())
    doc["identities"][-1]["seed"] += 1
    path.write_text(json.dumps(doc))
    with pytest.raises(BadInput, match="level hash or seed differ"):
        restore(path, sqlite_url)


def test_stale_rescue_after_a_resume_never_changes_the_completed_session(sqlite_url, monkeypatch):
    sid, rid, path = faulty_level_end(sqlite_url, "X03", monkeypatch)
    rec = Recorder(sqlite_url)  # the participant resumes: the level is played again
    info = rec.resume_session(sid)
    assert info.next_order == 1
    for order, lv in ((1, "b"), (2, "c")):
        r = rec.start_run(sid, lv, "g" * 64 if lv == "b" else "f" * 64, 1 + order, order)
        frames(rec, r, 1, 40)
        rec.end_run(r)
    rec.end_session(sid)
    rec.close()
    before = digest_and_runs(sqlite_url)
    code, _, err = cli(["--db", sqlite_url, "db", "rescue", str(path)])
    assert code == 2 and "is completed; a rescue never changes it" in err, err
    assert digest_and_runs(sqlite_url) == before
    statuses = read.sessions(sqlite_url)["status"].tolist()
    assert statuses == ["completed"]


def test_stale_rescue_during_a_resume_is_refused(sqlite_url, monkeypatch):
    sid, rid, path = faulty_level_end(sqlite_url, "X04", monkeypatch)
    rec = Recorder(sqlite_url)
    rec.resume_session(sid)
    r = rec.start_run(sid, "b", "g" * 64, 2, 1)
    frames(rec, r, 1, 40)
    rec.end_run(r)  # position 1 is completed by the new attempt
    with pytest.raises(BadInput, match="is running"):
        restore(path, sqlite_url)
    rec.end_session(sid, status="aborted")  # then stopped again before the last level
    rec.close()
    with pytest.raises(BadInput, match="would complete it twice"):
        restore(path, sqlite_url)
    runs = read.runs(sqlite_url).query("order == 1")
    assert sorted(runs["status"].tolist()) == ["aborted", "completed"]


def test_rescue_for_its_own_database_restores(sqlite_url, monkeypatch):
    sid, rid, path = faulty_level_end(sqlite_url, "X05", monkeypatch)
    counts = restore(path, sqlite_url)
    assert counts["frame"] == 120 and counts["probe_response"] == 1
    run = read.runs(sqlite_url).query(f"id == {rid}").iloc[0]
    assert run["status"] == "completed" and run["n_frames"] == 120
    assert cli(["--db", sqlite_url, "db", "verify", str(sid)])[0] == 0


def test_deleted_database_found_at_close_still_rescues_every_tick(sqlite_url):
    """No level end came (the caller closes the recorder): close() rescues it all."""
    rec = Recorder(sqlite_url)
    sid = rec.start_session("D03", "human", "run", 7, level_order=["a"])
    rid = rec.start_run(sid, "a", "h" * 64, 11, 0)
    frames(rec, rid, 1, 90)
    rec.flush()
    delete_database(sqlite_url)
    frames(rec, rid, 91, 120)
    with pytest.raises(StorageFault, match="was deleted") as info:
        rec.close()
    assert info.value.rescue_file is not None
    restore(info.value.rescue_file, sqlite_url)
    assert read.frames(rid, sqlite_url)["tick"].tolist() == list(range(1, 121))
    assert read.sessions(sqlite_url).iloc[0]["participant_code"] == "D03"


def test_a_transaction_never_commits_into_a_vanished_file(sqlite_url):
    rec = Recorder(sqlite_url, end_flush_s=2.0)
    sid = rec.start_session("D04", "human", "run", 7, level_order=["a", "b"])
    delete_database(sqlite_url)
    with pytest.raises(StorageFault, match="was deleted"):
        rec.start_run(sid, "a", "h" * 64, 11, 0)
    rec.close()


def test_a_backup_restored_over_the_live_file_gets_the_rest_from_the_rescue(sqlite_url, tmp_path):
    """The file is replaced by a backup taken after level 1: the rescue adds level 2."""
    import sqlite3

    rec = Recorder(sqlite_url, end_flush_s=2.0)
    sid = rec.start_session("D05", "human", "run", 7, level_order=["a", "b"])
    first = rec.start_run(sid, "a", "h" * 64, 11, 0)
    frames(rec, first, 1, 100)
    rec.end_run(first)
    db = Path(parse_url(sqlite_url).database)
    backup = tmp_path / "backup.sqlite"
    src, dst = sqlite3.connect(db), sqlite3.connect(backup)
    src.backup(dst)
    src.close()
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    # as it would be restored once the recording process had ended
    dst.execute("UPDATE session SET pid = ?", (int(gone.stdout),))
    dst.commit()
    dst.close()  # the last connection: its WAL is folded into the file
    second = rec.start_run(sid, "b", "g" * 64, 12, 1)
    frames(rec, second, 1, 80)
    rec.record_probe(second, tick=50, probe="p", question="q", scale="1-7", rating=2)
    rec.flush()
    frames(rec, second, 81, 160)
    delete_database(sqlite_url)  # the live file's WAL must not be read into the backup
    os.replace(backup, db)
    with pytest.raises(StorageFault, match="replaced by another file") as info:
        rec.end_run(second)
    rec.close()
    counts = restore(info.value.rescue_file, sqlite_url)
    assert counts["probe_response"] == 1
    runs = read.runs(sqlite_url).sort_values("order")
    assert runs["status"].tolist() == ["completed", "completed"]
    added = int(runs["id"].iloc[1])
    assert read.frames(added, sqlite_url)["tick"].tolist() == list(range(1, 161))
    assert read.frames(first, sqlite_url)["tick"].tolist() == list(range(1, 101))
    assert cli(["--db", sqlite_url, "db", "verify", str(sid)])[0] == 0
    assert restore(info.value.rescue_file, sqlite_url)["already_restored"]
