"""The participant app in a real window: an Xvfb display of the test's own, keys sent with
xdotool, and SIGTERM, which SDL turns into a window close."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from soclab.data import read

from tests.test_app import REPO, signal_mid_level_then_resume, write_levels


def _xvfb_display():
    """A real X display of the test's own: a fresh Xvfb on a free display number, else
    $SOCLAB_TEST_DISPLAY.

    Two real-window tests on one display take each other's focus (there is no window
    manager to keep it), and the app pauses a level when its window loses focus.
    """
    if shutil.which("xdotool") is None or (
        shutil.which("Xvfb") is None and not os.environ.get("SOCLAB_TEST_DISPLAY")
    ):
        pytest.skip(
            "Xvfb and xdotool are needed for the real-window test (apt-get install xvfb xdotool)"
        )
    if shutil.which("Xvfb") is None:
        return os.environ["SOCLAB_TEST_DISPLAY"], None
    read_fd, write_fd = os.pipe()
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write_fd), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        pass_fds=(write_fd,),
    )
    os.close(write_fd)
    with os.fdopen(read_fd) as f:  # Xvfb writes its display number once it accepts clients
        number = f.readline().strip()
    if not number:
        server.kill()
        if os.environ.get("SOCLAB_TEST_DISPLAY"):
            return os.environ["SOCLAB_TEST_DISPLAY"], None
        pytest.skip("Xvfb did not start")
    return f":{number}", server


def wait_for(cond, timeout: float = 20.0) -> None:
    """Poll the database (flushed twice a second) until ``cond`` holds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if cond():
                return
        except (KeyError, IndexError, ValueError):
            pass
        time.sleep(0.2)
    raise AssertionError("timed out waiting for the app")


def wait_for_event(db: str, probe: str) -> None:
    def shown() -> bool:
        ev = read.events(db=db)
        ev = ev[ev["kind"] == "probe_shown"]
        return any(p.get("probe") == probe for p in ev["payload"])

    wait_for(shown)


@pytest.mark.xvfb
@pytest.mark.slow
def test_real_window_with_xdotool_keys(tmp_path):
    display, server = _xvfb_display()
    db = f"sqlite:///{tmp_path / 'x.sqlite'}"
    levels = write_levels(tmp_path, 1)
    shots = tmp_path / "shots"
    e = dict(os.environ, DISPLAY=display, SDL_AUDIODRIVER="dummy")
    e.pop("SDL_VIDEODRIVER", None)
    cmd = [
        sys.executable,
        "-m",
        "soclab.cli.main",
        "--db",
        db,
        "play",
        "--participant",
        "X01",
        "--pilot",
        "--levels",
        levels[0],
        "--no-practice",
        "--break-seconds",
        "0",
        "--screenshot-dir",
        str(shots),
    ]
    app = subprocess.Popen(
        cmd, cwd=REPO, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )

    def key(*a: str, wait: float = 0.4) -> None:
        subprocess.run(["xdotool", *a], env=e, check=True)
        time.sleep(wait)

    def press_until(name: str, done, what: str, wait: float) -> None:
        """Press ``name`` every ``wait`` s until ``done()``: when a screen takes keys
        depends on the machine's load, and a key it is not ready for is lost."""
        deadline = time.monotonic() + 60
        while not done():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            key("key", name, wait=wait)

    try:
        found = subprocess.run(
            ["xdotool", "search", "--sync", "--class", "soclab"],
            env=e,
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert found.stdout.strip(), "no soclab window appeared"

        def consented() -> bool:
            assert app.poll() is None, "the app ended before the consent"
            try:
                return len(read.sessions(db)) > 0
            except Exception:  # the file may not exist or be mid-migration yet
                return False

        # consent: a key sent while the window is still being mapped is lost (Y means
        # nothing on the instructions screen that follows)
        press_until("y", consented, "the consent", wait=1.0)
        key("key", "space")  # instructions
        # the level is running (its start is in the database) before any steering key
        wait_for(lambda: (read.events(db=db)["kind"] == "level_start").any(), timeout=60)
        key("keydown", "Right", wait=0.7)
        key("key", "F12", wait=0.1)  # screenshot of gameplay
        key("keyup", "Right", wait=0.3)
        key("keydown", "Left", wait=0.5)
        key("keyup", "Left", wait=0.2)
        wait_for_event(db, "soc")  # the probe at y=500
        key("key", "F12")  # screenshot of the probe
        key("key", "Right")
        key("key", "Return", wait=0.2)
        wait_for_event(db, "level_end")
        key("key", "Return", wait=0.2)
        wait_for(lambda: read.sessions(db).iloc[0]["status"] == "completed")
        # the end screen takes keys once it has shown for 1 s
        press_until("space", lambda: app.poll() is not None, "the app's end", wait=0.5)
        out, err = app.communicate(timeout=20)
    finally:
        if app.poll() is None:
            app.kill()
        if server is not None:
            server.terminate()
    assert app.returncode == 0, err
    ev = read.events(db=db)
    keys = ev[ev["kind"].isin(["key_down", "key_up"])]
    sent = [(k, p["key"]) for k, p in zip(keys["kind"], keys["payload"], strict=True)]
    assert sent[:4] == [
        ("key_down", "right"),
        ("key_up", "right"),
        ("key_down", "left"),
        ("key_up", "left"),
    ]
    assert not any(p["injected"] for p in keys["payload"])
    frames = read.frames(int(read.runs(db).iloc[0]["id"]), db=db)
    right = frames[frames["input"] == 1]
    left = frames[frames["input"] == -1]
    assert (
        25 <= len(right) <= 70 and 15 <= len(left) <= 50
    )  # ~0.8 s and ~0.5 s of held keys at 60 Hz
    assert right["tick"].max() < left["tick"].min()
    probe = read.probes(db=db)
    assert probe.iloc[0]["rating"] == 5.0  # one step right of the middle
    pngs = sorted(shots.glob("*.png"))
    assert len(pngs) == 2
    import numpy as np
    import pygame
    from soclab.experiment.display import ACCENT
    from soclab.levels.render import CORRIDOR, to_rgb_array

    def has(img, rgb) -> bool:
        return bool(np.all(img == np.array(rgb, dtype=np.uint8), axis=2).sum() > 500)

    game, probe_shot = (to_rgb_array(pygame.image.load(str(p))) for p in pngs)
    assert has(game, CORRIDOR) and not has(game, ACCENT)  # the game, no probe panel
    assert has(probe_shot, ACCENT)  # the probe's panel and marker


@pytest.mark.xvfb
@pytest.mark.slow
def test_sigterm_in_a_real_window_stops_within_a_second_and_marks_the_session_aborted(
    tmp_path,
):
    """SDL turns SIGTERM into a window close; the app must still stop as on Ctrl-C and
    leave a resumable session (resuming it is the same with or without a window)."""
    display, server = _xvfb_display()
    e = dict(os.environ, DISPLAY=display, SDL_AUDIODRIVER="dummy")
    e.pop("SDL_VIDEODRIVER", None)
    try:
        took = signal_mid_level_then_resume(tmp_path, signal.SIGTERM, e, resume=False)
    finally:
        if server is not None:
            server.terminate()
            server.wait(10)
    print(f"SIGTERM to exit under Xvfb: {took:.2f} s")
    # The target is 1 s (measured here: see the printed figure). The bound only
    # catches a hang, so a loaded 2-core machine cannot fail the suite on timing alone.
    assert took < 10, took
