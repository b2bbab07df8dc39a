"""Signals always stop: never swallowed, deferred only to a safe point, a second one at once.

A signal that lands where Python cannot raise (inside a weakref callback, as
SQLAlchemy's while the schema is created) would be printed as "Exception ignored" and
lost, and a second one ignored with it, unless the handler defers it to a safe point. Each test below runs a small
program in a process of its own, times the signal into the critical place from inside
(so no sleep races the machine), and polls with generous timeouts.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from soclab.common import signals

REPO = Path(__file__).resolve().parents[1]
ENV = os.environ | {"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}


def start(code: str, tmp_path: Path) -> subprocess.Popen:
    script = tmp_path / "prog.py"
    script.write_text(textwrap.dedent(code))
    return subprocess.Popen(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def poll(path: Path, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"{path.name} did not appear within {timeout:.0f} s")
        time.sleep(0.02)


#: Sends SIGTERM to the process from inside a weakref callback, at the first CREATE TABLE.
KILL_IN_SCHEMA = """
import os, signal, sys, weakref
from pathlib import Path
from sqlalchemy import Engine, event

fired = []

class Thing:
    pass

def kill_from_a_weakref_callback():
    thing = Thing()
    def callback(_ref):
        os.kill(os.getpid(), signal.SIGTERM)
        Path("signalled").touch()
        for _ in range(100_000):  # the handler runs in here, inside the callback
            pass
    ref = weakref.ref(thing, callback)
    del thing

@event.listens_for(Engine, "before_cursor_execute")
def in_schema_creation(conn, cursor, statement, *args):
    if statement.lstrip().upper().startswith("CREATE TABLE") and not fired:
        fired.append(1)
        kill_from_a_weakref_callback()
"""


@pytest.mark.slow
def test_sigterm_timed_into_schema_creation_stops_play(tmp_path):
    """A brand-new database, SIGTERM while its tables are created: play stops, exit 143."""
    url = f"sqlite:///{tmp_path / 'new.sqlite'}"
    proc = start(
        KILL_IN_SCHEMA
        + f"""
from soclab.cli.main import main
sys.exit(main(["--db", "{url}", "play", "--participant", "S01", "--agent", "bot",
               "--fast", "--levels", "a"]))
""",
        tmp_path,
    )
    out, err = proc.communicate(timeout=180)
    assert (tmp_path / "signalled").exists(), err
    assert proc.returncode == 143, (out, err)
    assert "started: run" not in out and "completed" not in out, out
    assert "Exception ignored" not in err and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0], lines


def test_sigterm_swallowed_by_a_weakref_callback_is_delivered_again(tmp_path):
    """Outside any deferred block: the raise is swallowed, then delivered a moment later."""
    proc = start(
        """
import os, signal, sys, time, weakref
from soclab.common import signals

class Thing:
    pass

def callback(_ref):
    os.kill(os.getpid(), signal.SIGTERM)
    for _ in range(100_000):
        pass

try:
    with signals.handling_signals():
        thing = Thing()
        ref = weakref.ref(thing, callback)
        del thing  # the Terminated raised in the callback is "ignored" by Python
        print("went on", flush=True)
        for _ in range(3000):
            time.sleep(0.01)
        sys.exit(0)
except signals.Terminated as exc:
    print("stopped", exc.name, flush=True)
    sys.exit(exc.exit_status)
""",
        tmp_path,
    )
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, (out, err)
    assert "stopped SIGTERM" in out and "Exception ignored" not in err, (out, err)


def test_a_second_signal_stops_while_the_first_waits_for_a_safe_point(tmp_path):
    proc = start(
        """
import os, signal, time
from pathlib import Path
from soclab.common import signals

with signals.handling_signals():
    with signals.deferred():  # e.g. a schema creation that hangs on a lock
        os.kill(os.getpid(), signal.SIGTERM)
        Path("first").touch()
        while True:
            time.sleep(0.01)
""",
        tmp_path,
    )
    poll(tmp_path / "first")
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "stopped by a second SIGTERM" in err, (out, err)


def test_a_second_signal_stops_a_cleanup_that_hangs(tmp_path):
    proc = start(
        """
import os, signal, time
from pathlib import Path
from soclab.common import signals

with signals.handling_signals():
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(30)
    finally:  # the cleanup of the first signal never ends (a database that hangs)
        Path("cleaning").touch()
        while True:
            time.sleep(0.01)
""",
        tmp_path,
    )
    poll(tmp_path / "cleaning")
    proc.send_signal(signal.SIGHUP)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 129 and "stopped by a second SIGHUP" in err, (out, err)


def test_a_deferred_block_finishes_then_raises():
    done = []
    with pytest.raises(signals.Terminated), signals.handling_signals():
        with signals.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler ran during the sleep, and did not raise
            done.append("block")
        done.append("after")  # never reached: the block's end is the safe point
    assert done == ["block"]


def test_checkpoint_raises_a_pending_signal_once():
    with signals.handling_signals():
        signals.checkpoint()  # nothing pending: a no-op
        with pytest.raises(signals.Terminated):
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(0.05)
        signals.checkpoint()  # delivered already: not raised again
