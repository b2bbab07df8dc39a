"""Signals end every long command like Ctrl-C; progress bars only on a terminal.

The command-level tests start each command in a session of its own (so its process
group holds the command, its pool workers and multiprocessing's resource tracker),
send SIGTERM once the work is under way (seen in the process table or on the
terminal, never after a guessed delay), and then check that the whole group is
gone and that nothing but one line was printed.
"""

from __future__ import annotations

import fcntl
import os
import pty
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest
from soclab.common import progress, signals

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ the mechanism
def test_sigterm_and_sighup_raise_terminated_with_the_shell_exit_status():
    before = signal.getsignal(signal.SIGTERM)
    for sig, status in ((signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)):
        with pytest.raises(signals.Terminated) as exc, signals.handling_signals():
            os.kill(os.getpid(), sig)
            time.sleep(5)  # the handler raises here, in the main thread
        assert exc.value.exit_status == status and signals.received() == sig
        assert isinstance(exc.value, KeyboardInterrupt)  # Ctrl-C clean-up runs for it too
    assert signal.getsignal(signal.SIGTERM) is before  # restored after the block


def test_cleanups_run_before_the_exception_and_only_inside_their_block():
    calls = []
    with pytest.raises(signals.Terminated), signals.handling_signals():
        with signals.on_signal(lambda: calls.append("inner")):
            pass
        with signals.on_signal(lambda: calls.append("outer")):
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(5)
    assert calls == ["outer"]


def test_reassert_takes_the_handler_back_from_a_library():
    with signals.handling_signals():
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # what SDL does at display init
        signals.reassert()
        assert signal.getsignal(signal.SIGTERM) is signals._handler


def test_a_pool_stops_at_once_and_leaves_no_worker():
    """Leaving the runner on a signal does not wait for the workers' (long) tasks."""
    import multiprocessing as mp

    from soclab.analysis.scaleout import TaskRunner

    threading.Timer(3.0, os.kill, (os.getpid(), signal.SIGTERM)).start()
    t0 = time.monotonic()
    with pytest.raises(signals.Terminated), signals.handling_signals():
        with TaskRunner(workers=2) as runner:
            runner.map(time.sleep, [60, 60, 60])
    assert time.monotonic() - t0 < 30  # the tasks would take 90 s
    deadline = time.monotonic() + 20
    while mp.active_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not mp.active_children()


def test_progress_bars_never_in_json_or_off_a_terminal(capsys):
    assert progress.wanted(json_output=True) is False
    assert progress.wanted() is False  # pytest captures: not a terminal
    with progress.bar(progress.wanted(), total=3, desc="x") as bar:
        for _ in range(3):
            bar.update()
    assert capsys.readouterr() == ("", "")


def test_a_sigterm_while_a_bar_is_built_stops_after_it_and_leaves_no_half_built_bar(monkeypatch):
    """SIGTERM inside tqdm's constructor, before it sets the bar's position: the signal
    is raised once the bar is whole, so its finaliser has nothing to trip over."""
    import gc

    from tqdm import tqdm

    free_pos = tqdm._get_free_pos.__func__

    def signalled_free_pos(cls, instance=None):
        os.kill(os.getpid(), signal.SIGTERM)  # lands here, inside tqdm.__init__
        return free_pos(cls, instance)

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    monkeypatch.setattr(tqdm, "_get_free_pos", classmethod(signalled_free_pos))
    with pytest.raises(signals.Terminated) as exc, signals.handling_signals():
        progress.bar(True, total=3, desc="x")
        time.sleep(5)  # not reached: the signal is raised as the bar is complete
    assert exc.value.signum == signal.SIGTERM
    del exc
    gc.collect()  # the bar's finaliser has run
    assert [u.exc_value for u in unraisable] == []


# ------------------------------------------------------------------ whole commands
def _env() -> dict[str, str]:
    e = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    e.pop("DISPLAY", None)
    e["PYTHONWARNINGS"] = "always"  # a leaked-semaphore warning must show
    return e


def _group(pgid: int) -> list[int]:
    """Live (not zombie) processes of a process group."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(entry.name))
    return out


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _soclab(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "soclab.cli.main", *args],
        cwd=kw.pop("cwd"),
        env=_env() | kw.pop("env", {}),
        start_new_session=True,
        **kw,
    )


def _assert_stopped_cleanly(proc: subprocess.Popen, err: str, sig: int = signal.SIGTERM) -> None:
    assert proc.returncode == 128 + sig, err
    _wait(lambda: not _group(proc.pid), 30, "the command's workers to end")
    assert "Traceback" not in err and "leaked" not in err, err
    assert err.strip().splitlines()[-1].startswith("soclab: stopped by SIGTERM"), err


@pytest.mark.slow
@pytest.mark.parametrize(
    "args",
    [
        [
            "recover",
            "--n",
            "4",
            "--reps",
            "1",
            "--levels",
            "f",
            "--sim-reps",
            "2",
            "--workers",
            "2",
        ],
        ["paper", "--seeds", "3", "--workers", "2", "--out", "out", "--no-progress"],
    ],
    ids=["recover", "paper"],
)
def test_sigterm_stops_a_command_with_workers_and_leaves_no_process(tmp_path, args):
    db = f"sqlite:///{tmp_path / 'w.sqlite'}"
    proc = _soclab("--db", db, *args, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    try:
        # the parent and two workers (spawned ones with a resource tracker): at work
        _wait(lambda: len(_group(proc.pid)) >= 3 or proc.poll() is not None, 120, "workers")
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.5)  # let the workers pick up their tasks
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    _assert_stopped_cleanly(proc, err)
    if args[0] == "recover":  # off a terminal, recover writes nothing else at all
        assert err == "soclab: stopped by SIGTERM\n"


def _on_a_terminal(
    args: list[str], cwd: Path, pattern: str, then=None, env=None
) -> tuple[subprocess.Popen, str]:
    """Start ``soclab ARGS`` with stdout and stderr on a pseudo-terminal; SIGTERM it once
    ``pattern`` has appeared there (and ``then()`` holds). Returns the process and its output."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100x24
    proc = _soclab(
        *args, cwd=cwd, stdout=slave, stderr=slave, stdin=subprocess.DEVNULL, env=env or {}
    )
    os.close(slave)
    seen = b""
    try:
        deadline = time.monotonic() + 120
        while pattern.encode() not in seen and time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    seen += os.read(master, 65536)
                except OSError:
                    break
        assert pattern.encode() in seen, seen.decode(errors="replace")
        if then is not None:
            _wait(then, 120, "the command to be at work")
        os.kill(proc.pid, signal.SIGTERM)
        proc.wait(60)
        while select.select([master], [], [], 0.5)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
    finally:
        os.close(master)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc, seen.decode(errors="replace")


@pytest.mark.slow
def test_bench_app_shows_progress_on_a_terminal_and_stops_on_sigterm(tmp_path):
    """``bench`` plays headless; SIGTERM must stop it, not open the Quit? dialog and hang."""
    from soclab.data import read

    tmp = tmp_path / "tmp"  # where the bench keeps its throw-away database
    tmp.mkdir()

    def playing() -> bool:  # the bench's level is under way: frames are in its database
        dbs = list(tmp.glob("*/bench.sqlite"))
        try:
            return bool(dbs) and len(read.frames(1, db=f"sqlite:///{dbs[0]}")) > 60
        except Exception:
            return False
        finally:
            read.dispose()

    proc, out = _on_a_terminal(
        ["bench", "--only", "app"], tmp_path, "bench: app", then=playing, env={"TMPDIR": str(tmp)}
    )
    assert proc.returncode == 143, out
    _wait(lambda: not _group(proc.pid), 30, "the bench's processes to end")
    assert "Traceback" not in out and "soclab: stopped by SIGTERM" in out
    assert not list(tmp.iterdir())  # it cleaned up after itself on the way out


@pytest.mark.slow
def test_recover_shows_progress_on_a_terminal_and_nothing_extra_under_json(tmp_path):
    args = ["recover", "--n", "4", "--reps", "1", "--levels", "f", "--sim-reps", "2"]
    proc, out = _on_a_terminal([*args, "--workers", "1"], tmp_path, "recover: fits")
    assert proc.returncode == 143 and "Traceback" not in out, out
    # --json: the same work writes nothing to stderr; stopped, exactly the one line
    proc = _soclab(
        *args, "--json", cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        # its two workers at work (the default): well into it, past every import
        _wait(lambda: len(_group(proc.pid)) >= 4 or proc.poll() is not None, 120, "workers")
        time.sleep(0.5)
        os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143 and out == ""
    assert err == "soclab: stopped by SIGTERM\n"
