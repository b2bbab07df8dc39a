"""The participant app end to end: bot sessions headless, kill and resume, bad input
(the real window: tests/test_app_window.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from soclab.common.seeding import participant_number
from soclab.data import read
from soclab.experiment.plan import level_order

from tests.cliout import problem_text
from tests.clirun import soclab_here

REPO = Path(__file__).resolve().parents[1]

LEVEL = """
[level]
id = "{id}"
length = {length}
[walls]
left = [[250, 0], [250, {length}]]
right = [[550, 0], [550, {length}]]
[[obstacles]]
x = 400
y = {oy}
r = 25
[[drift]]
y0 = 300
y1 = {dy1}
direction = "right"
strength = 30
marker = "{marker}"
[[probes]]
y = {py}
"""


def write_levels(
    tmp: Path, n: int, length: int = 900, lengths: list[int] | None = None
) -> list[str]:
    """``n`` short levels of ``length`` px (or of ``lengths``, one each; at least 450),
    a probe at y = 500 or at the end, whichever comes first."""
    paths = []
    for i, ln in enumerate(lengths or [length] * n):
        p = tmp / f"lv{i}.toml"
        marker = "yellow" if i % 2 == 0 else "none"
        p.write_text(
            LEVEL.format(
                id=f"short_{i}",
                length=ln,
                oy=ln - 300,
                dy1=ln - 100,
                py=min(500, ln),
                marker=marker,
            )
        )
        paths.append(str(p))
    return paths


def write_stopped_levels(tmp: Path, code: str, second: int = 1200) -> list[str]:
    """Three levels for a session of ``code`` stopped in the second one it plays (in its
    counterbalanced order): that one ``second`` px long, the others 130 ticks.

    1200 px are 400 ticks, of which the session plays 120 (seen flushed in the database)
    before it is stopped; where no paced replay of the level follows, 6000 px (33 s)
    leave a loaded machine no chance to end the level before the test has seen them."""
    ids = [f"short_{i}" for i in range(3)]
    _, order = level_order(ids, participant_number(code))
    return write_levels(tmp, 3, lengths=[second if i == order[1] else 450 for i in ids])


def env() -> dict[str, str]:
    e = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    e.pop("DISPLAY", None)
    return e


def play_cmd(db: str, code: str, levels: list[str], *extra: str, agent: str = "bot") -> list[str]:
    """``soclab play`` for a pilot session on short levels, no practice, no breaks."""
    return [
        sys.executable, "-m", "soclab.cli.main", "--db", db, "play", "--participant", code,
        "--pilot", "--agent", agent, "--levels", ",".join(levels), "--no-practice",
        "--break-seconds", "0", *extra,
    ]  # fmt: skip


def play(db: str, code: str, levels: list[str], *extra: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        play_cmd(db, code, levels, *extra),
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env(),
        timeout=120,
        **kw,
    )


@pytest.mark.slow
def test_bot_session_over_two_levels_is_recorded_completely(tmp_path):
    db = f"sqlite:///{tmp_path / 'app.sqlite'}"
    levels = write_levels(tmp_path, 2, length=500)
    proc = play(db, "P007", levels)
    assert proc.returncode == 0, proc.stderr
    sess = read.sessions(db)
    assert list(sess["status"]) == ["completed"] and list(sess["mode"]) == ["pilot"]
    cell, order = level_order(["short_0", "short_1"], participant_number("P007"))
    assert (
        sess.iloc[0]["counterbalancing_cell"] == cell and list(sess.iloc[0]["level_order"]) == order
    )
    assert sess.iloc[0]["display"]["refresh_hz"] > 0
    runs = read.runs(db)
    assert list(runs["level_id"]) == order and set(runs["status"]) == {"completed"}
    for _, run in runs.iterrows():
        frames = read.frames(int(run["id"]), db=db)
        assert len(frames) == run["summary"]["ticks"] > 120
        assert list(frames["tick"]) == list(range(1, len(frames) + 1))  # no tick lost
        assert {"dropped_frames", "frame_intervals_ms"} <= set(run["summary"])
        assert len(run["summary"]["frame_intervals_ms"]) == run["summary"]["frames"]
        ev = read.events(db=db)
        ev = ev[ev["run_id"] == run["id"]]
        keys = ev[ev["kind"].isin(["key_down", "key_up"])]
        assert len(keys) >= 2 and keys["t_ns"].notna().all()
        # Steering in the frames comes from those key events.
        assert (frames["input"] != 0).any()
        probes = read.probes(db=db)
        probes = probes[probes["run_id"] == run["id"]]
        assert list(probes["probe"]) == ["soc", "level_end"]
        assert probes["rating"].between(1, 7).all() and (probes["rt_ms"] > 0).all()


def _second_level_frames(db: str) -> int:
    """Frames of the second run recorded so far (0 until the first level is complete)."""
    runs = read.runs(db)
    if len(runs) < 2 or runs.iloc[0]["status"] != "completed":
        return 0
    return len(read.frames(int(runs.iloc[1]["id"]), db=db))


def _wait_db(cond, proc: subprocess.Popen, what: str, timeout: float = 180.0) -> None:
    """Poll the database (flushed twice a second) until ``cond()``; generous for a loaded machine."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the app ended before {what}"
        try:
            if cond():
                return
        except Exception:  # the file may not exist or be mid-migration yet
            pass
        finally:
            read.dispose()
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
def test_kill_mid_level_then_resume_at_the_unfinished_level(tmp_path):
    db = f"sqlite:///{tmp_path / 'kill.sqlite'}"
    levels = write_stopped_levels(tmp_path, "P011", second=6000)
    cmd = play_cmd(db, "P011", levels)
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        _wait_db(lambda: _second_level_frames(db) > 120, proc, "the second level")
        seen = _second_level_frames(db)
        # The recorder keeps flushing while the level runs: wait for more frames in the
        # database (its state, not a guessed delay), then kill without warning.
        _wait_db(lambda: _second_level_frames(db) >= seen + 20, proc, "more frames")
        flushed = _second_level_frames(db)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    read.dispose()
    runs = read.runs(db)
    second = int(runs.iloc[1]["id"])
    frames = read.frames(second, db=db)
    # Everything flushed before the kill is there, with no tick missing.
    assert len(frames) >= flushed >= seen + 20
    assert list(frames["tick"]) == list(range(1, len(frames) + 1))
    first = runs.iloc[0]
    assert len(read.frames(int(first["id"]), db=db)) == first["summary"]["ticks"]

    # The next start marks the dead session aborted and resumes at the second level
    # (unpaced: the 2000 ticks of the level take a second, not 33).
    proc = play(db, "P011", levels, "--fast")
    assert proc.returncode == 0, proc.stderr
    assert "resuming session" in proc.stdout and "at level 2 of 3" in proc.stdout
    read.dispose()
    sess = read.sessions(db)
    assert len(sess) == 1 and sess.iloc[0]["status"] == "completed"
    ev = read.events(db=db)
    assert (ev["kind"].str.contains("abort")).any() or (ev["kind"].str.contains("resum")).any()
    runs = read.runs(db)
    by_order = runs.groupby("order")
    assert len(by_order.get_group(0)) == 1  # the finished level is not played again
    again = by_order.get_group(1)
    assert (
        len(again) == 2
        and again["seed"].nunique() == 1
        and list(again["status"]) == ["aborted", "completed"]
    )
    assert runs[runs["order"] == 2]["status"].tolist() == ["completed"]


def signal_mid_level_then_resume(
    tmp_path, sig: int, environ: dict[str, str], resume: bool = True
) -> float:
    """Send ``sig`` during the second level; check the stop, then (``resume``) that the
    same command resumes there. Returns the seconds from the signal to the process's exit."""
    db = f"sqlite:///{tmp_path / 'sig.sqlite'}"
    levels = write_stopped_levels(tmp_path, "P012", second=1200 if resume else 6000)
    cmd = play_cmd(db, "P012", levels)
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=environ, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        _wait_db(lambda: _second_level_frames(db) > 120, proc, "the second level")
        t0 = time.monotonic()
        proc.send_signal(sig)
        proc.wait(60)
        took = time.monotonic() - t0
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, err
    lines = problem_text(err).strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "marked aborted" in lines[0], err
    assert "level 1 of 3" in out and "level 2 of 3" in out and "completed" in out
    read.dispose()
    sess = read.sessions(db)
    assert list(sess["status"]) == ["aborted"]  # marked by the app itself, not the next start
    runs = read.runs(db)
    assert list(runs["status"]) == ["completed", "aborted"]
    frames = read.frames(int(runs.iloc[1]["id"]), db=db)
    assert len(frames) > 120 and list(frames["tick"]) == list(range(1, len(frames) + 1))
    assert runs.iloc[1]["summary"]["ticks"] >= 120  # the stopped run's summary is stored
    ev = read.events(db=db)
    quit_ev = ev[ev["kind"] == "session_quit"]
    assert [p["reason"] for p in quit_ev["payload"]] == [f"signal {name}"]
    if not resume:
        return took

    # the same command again, unpaced (--fast changes the pacing, not the session): the
    # 400 ticks of the second level and the third level take a second, not nine
    again = subprocess.run(
        [*cmd, "--fast"], cwd=REPO, env=environ, capture_output=True, text=True, timeout=300
    )
    assert again.returncode == 0, again.stderr
    assert "resuming session" in again.stdout and "at level 2 of 3" in again.stdout
    read.dispose()
    assert list(read.sessions(db)["status"]) == ["completed"]
    runs = read.runs(db)
    assert list(runs["order"]) == [0, 1, 1, 2]
    assert list(runs["status"]) == ["completed", "aborted", "completed", "completed"]
    return took


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_signal_mid_level_marks_aborted_and_the_same_command_resumes(tmp_path, sig):
    # Resuming after SIGTERM is enough to show that any of the three leaves a resumable session.
    took = signal_mid_level_then_resume(tmp_path, sig, env(), resume=sig == signal.SIGTERM)
    # The target is 1 s; the bound here only catches a hang (a SIGTERM that opens the
    # Quit? dialog waits for ever) without failing on a loaded machine.
    assert took < 10, took


def _quit_script(monkeypatch, script: dict[str, list]) -> None:
    """Post ``script[title]`` (pygame events) the first time the screen titled ``title`` shows."""
    import pygame
    from soclab.experiment.display import Display

    shown: set[str] = set()
    draw = Display.draw_text

    def draw_and_post(self, paragraphs, *, title=None, footer=None):
        draw(self, paragraphs, title=title, footer=footer)
        if title in script and title not in shown:
            shown.add(title)
            for ev in script[title]:
                pygame.event.post(ev)

    monkeypatch.setattr(Display, "draw_text", draw_and_post)


def _key(key: int):
    import pygame

    return pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0)


def _options(tmp_path, code: str):
    from soclab.experiment.session_setup import PlayOptions

    return PlayOptions(
        participant=code,
        db=f"sqlite:///{tmp_path / 'q.sqlite'}",
        pilot=True,
        levels=write_levels(tmp_path, 1, length=500),
        practice=False,
        break_seconds=0,
    )


def test_quitting_on_the_consent_screen_ends_cleanly_with_nothing_recorded(tmp_path, monkeypatch):
    import pygame
    from soclab.experiment.session import run_session

    # The window's close button on the consent screen, then Y on "Quit?"
    _quit_script(
        monkeypatch, {"Welcome": [pygame.event.Event(pygame.QUIT)], "Quit?": [_key(pygame.K_y)]}
    )
    opts = _options(tmp_path, "Q001")
    assert run_session(opts) == 3
    assert len(read.sessions(opts.db)) == 0  # no consent, no session
    read.dispose()


def test_quitting_on_the_instructions_screen_marks_the_session_aborted(tmp_path, monkeypatch):
    import pygame
    from soclab.experiment.session import run_session

    _quit_script(
        monkeypatch,
        {
            "Welcome": [_key(pygame.K_y)],
            "Instructions": [pygame.event.Event(pygame.QUIT)],
            "Quit?": [_key(pygame.K_y)],
        },
    )
    opts = _options(tmp_path, "Q002")
    assert run_session(opts) == 3
    assert list(read.sessions(opts.db)["status"]) == ["aborted"]
    assert len(read.runs(opts.db)) == 0
    read.dispose()


def test_the_close_button_asks_and_no_goes_back(tmp_path, monkeypatch):
    """A person's close click (SDL_QUIT) opens "Quit?"; N returns to the screen it came from."""
    import pygame
    from soclab.experiment.display import Display
    from soclab.experiment.session import run_session

    titles: list[str | None] = []
    draw = Display.draw_text
    then = {
        ("Welcome",): pygame.event.Event(pygame.QUIT),  # the close button
        ("Welcome", "Quit?"): _key(pygame.K_n),  # no, go back
        ("Welcome", "Quit?", "Welcome"): _key(pygame.K_y),  # consent after all
    }

    def record(self, paragraphs, *, title=None, footer=None):
        draw(self, paragraphs, title=title, footer=footer)
        if not titles or titles[-1] != title:
            titles.append(title)
            if tuple(titles) in then:
                pygame.event.post(then[tuple(titles)])
            elif title == "Instructions":  # the level would follow: the test ends here
                raise SystemExit("instructions reached")

    monkeypatch.setattr(Display, "draw_text", record)
    opts = _options(tmp_path, "Q003")
    with pytest.raises(SystemExit, match="instructions reached"):
        run_session(opts)
    assert titles == ["Welcome", "Quit?", "Welcome", "Instructions"]
    read.dispose()


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--participant", "P001", "--levels", "zz_unknown"], "level 'zz_unknown'"),
        (["--participant", "Hans Müller"], "--participant 'Hans Müller'"),
        (
            ["--db", "postgresql+psycopg://nobody@127.0.0.1:1/none", "--participant", "P001"],
            "127.0.0.1",
        ),
    ],
)
def test_bad_input_one_line_exit_2_before_any_window(tmp_path, args, expect):
    if "--db" not in args:
        args = ["--db", f"sqlite:///{tmp_path / 'x.sqlite'}", *args]
    db_at = args.index("--db")
    db_args, rest = args[db_at : db_at + 2], args[:db_at] + args[db_at + 2 :]
    cmd = [sys.executable, "-m", "soclab.cli.main", *db_args, "play", "--agent", "bot", *rest]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env(), timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_completed_code_is_refused(tmp_path):
    db = f"sqlite:///{tmp_path / 'done.sqlite'}"
    levels = write_levels(tmp_path, 1, length=500)
    argv = play_cmd(db, "P020", levels, "--fast")[3:]  # the same command, in this process
    assert soclab_here(*argv).returncode == 0
    again = soclab_here(*argv)
    read.dispose()
    assert again.returncode == 2 and "already completed" in again.stderr


@pytest.mark.slow
def test_model_through_the_app_plays_exactly_as_the_model_alone(tmp_path):
    """The app's model agent decides once per tick, so its run equals model.simulation.simulate."""
    import numpy as np
    from soclab.levels.format import load_level_file
    from soclab.model.params import ModelParams
    from soclab.model.simulation import simulate

    db = f"sqlite:///{tmp_path / 'm.sqlite'}"
    levels = write_levels(tmp_path, 1)
    # Unpaced: the model decides once per tick whatever the pacing.
    cmd = play_cmd(db, "M05", levels, "--k", "0.5", "--threshold", "0.7", "--fast", agent="model")
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    run = read.runs(db).iloc[0]
    frames = read.frames(int(run["id"]), db=db)
    result = simulate(
        load_level_file(levels[0]),
        ModelParams.full(k=0.5, threshold=0.7),
        [int(run["seed"])],
        record_frames=True,
    )
    alone = result.frames["input"][: len(frames), 0]
    assert np.array_equal(frames["input"].to_numpy(), alone)
    assert np.array_equal(frames["x"].to_numpy(), result.frames["x"][: len(frames), 0])
    assert len(read.model_frames(int(run["id"]), db=db)) == len(frames)
