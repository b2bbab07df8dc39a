"""The shared measures (docs/design.md §5): strategy-change detector, SoC around changes, crashes.

Hand-made inputs first (what counts and what does not), then the same functions on
a human-like recorded run (the scripted bot, through the Recorder and
``data.read``) and on a recorded model run.
"""

from __future__ import annotations

import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from soclab.analysis.measures import (
    ACTR_STEP_S,
    DT,
    STEP_S,
    count_strategy_changes,
    crashes,
    mean_soc_around_changes,
    soc_around_changes,
    strategy_change_mask,
    strategy_changes,
    strategy_changes_batch,
)
from soclab.analysis.measures_runs import measures_by_run, run_measures
from soclab.analysis.strategy_steps import step_directions
from soclab.common.errors import BadInput

REPO = Path(__file__).resolve().parents[1]
STEP = 3  # ticks per 50 ms step at 60 Hz


def seq(*parts: tuple[int, int]) -> np.ndarray:
    """Input per tick from (value, number of 50 ms steps) pairs."""
    return np.concatenate([np.full(n * STEP, v, dtype=np.int8) for v, n in parts])


# The hand-made inputs are written in 50 ms steps (``seq``) and scored at 50 ms steps,
# where a step averages 3 ticks; the default 10 ms steps have a test of their own.
changes50 = partial(strategy_changes, step_s=ACTR_STEP_S)
count50 = partial(count_strategy_changes, step_s=ACTR_STEP_S)
mask50 = partial(strategy_change_mask, step_s=ACTR_STEP_S)


# ------------------------------------------------------------- hand-made inputs
def test_reversal_held_six_steps_counts_at_its_onset():
    u = seq((0, 10), (1, 8), (-1, 6), (0, 4))
    # the reversal (left) at step 18 is the change; the first held run (right, step 10)
    # leaves the straight lead-in and is not a change unless asked for
    np.testing.assert_allclose(changes50(u), [18 * 0.05])
    np.testing.assert_allclose(changes50(u, count_first=True), [10 * 0.05, 18 * 0.05])


def test_the_first_held_run_is_not_a_change_by_default():
    # one held run only (the first reaction to the first obstacle): no change
    u = seq((0, 10), (1, 8), (0, 10))
    assert changes50(u).size == 0
    assert count50(u)[0] == 0
    assert mask50(u)[0].sum() == 0
    assert changes50(u, count_first=True).size == 1
    # the first held run is the first *held* one: a short burst before it does not use it up
    u = seq((0, 4), (-1, 3), (0, 2), (1, 8), (-1, 7))
    np.testing.assert_allclose(changes50(u), [17 * 0.05])


def test_the_default_step_is_the_authors_10_ms_on_60_hz_input():
    assert STEP_S == 0.01 and ACTR_STEP_S == 0.05
    # 6 steps of 10 ms = 60 ms: 4 ticks of one key (66.7 ms) are held, 3 ticks (50 ms) not
    lead = np.zeros(30, dtype=np.int8)
    held = np.concatenate([lead, np.ones(20, np.int8), -np.ones(4, np.int8), np.zeros(20, np.int8)])
    short = np.concatenate(
        [lead, np.ones(20, np.int8), -np.ones(3, np.int8), np.zeros(20, np.int8)]
    )
    t_held = strategy_changes(held)
    np.testing.assert_allclose(t_held, [50 * DT])  # the reversal's first tick
    np.testing.assert_array_equal(t_held, strategy_changes(held, step_s=0.01))
    assert strategy_changes(short).size == 0
    # ... where 50 ms steps see neither reversal (4 ticks < 6 steps of 3 ticks)
    assert changes50(held).size == 0
    d, first_tick = step_directions(held, DT, STEP_S, 0.5)
    assert d.shape[1] == int(np.ceil(held.size * DT / STEP_S - 1e-9))
    assert first_tick[0] == 0 and np.all(np.diff(first_tick) >= 0)
    # the batched forms and lengths agree with the single-run function at 10 ms too
    u = np.stack([held, np.concatenate([held[:60], np.zeros(14, np.int8)])])
    counts = count_strategy_changes(u, lengths=[74, 60])
    alone = [strategy_changes(held), strategy_changes(held[:60])]
    assert counts.tolist() == [a.size for a in alone] == [1, 1]
    times = strategy_changes_batch(u, lengths=[74, 60])
    for got, want in zip(times, alone, strict=True):
        np.testing.assert_allclose(got, want)
    # a reversal held for 5 steps of 50 ms (15 ticks) counts at 10 ms, not at 50 ms
    u = seq((0, 10), (1, 8), (-1, 5), (0, 10))
    np.testing.assert_allclose(strategy_changes(u), [18 * 0.05])
    assert changes50(u).size == 0


def test_reversal_held_five_steps_does_not_count():
    u = seq((0, 10), (1, 8), (-1, 5), (0, 10))
    assert changes50(u).size == 0
    np.testing.assert_allclose(changes50(u, count_first=True), [0.5])
    # ... and with a minimum hold of 5 it would
    np.testing.assert_allclose(changes50(u, min_hold=5), [18 * 0.05])


def test_reversal_cut_short_by_the_end_of_the_run_does_not_count():
    u = seq((0, 2), (1, 7), (-1, 5))
    assert changes50(u).size == 0
    assert changes50(seq((0, 2), (1, 7), (-1, 6))).size == 1


def test_jitter_is_not_a_strategy_change():
    ticks = 600
    per_tick = np.where(np.arange(ticks) % 2 == 0, 1, -1)  # alternate every tick
    per_step = np.repeat(np.where(np.arange(ticks // STEP) % 2 == 0, 1, -1), STEP)
    rng = np.random.default_rng(5)
    # random bursts of 1-4 steps, alternating direction: never held for 6 steps
    bursts = np.concatenate([np.full(STEP * int(rng.integers(1, 5)), (-1) ** i) for i in range(80)])
    for u in (per_tick, per_step, bursts):
        assert changes50(u).size == 0
    # pulsing 1 tick in 3 (as when compensating a weak drift) is below significance
    pulse = np.tile([1, 0, 0], 100)
    assert changes50(pulse).size == 0
    # 2 ticks in 3 is a significant direction, and held for 100 steps it is one held run
    assert changes50(np.tile([1, 1, 0], 100), count_first=True).size == 1
    assert changes50(np.concatenate([np.tile([1, 1, 0], 10), -np.ones(18)])).size == 1


def test_same_direction_after_a_pause_or_a_short_opposite_burst_is_one_strategy():
    assert changes50(seq((1, 6), (0, 20), (1, 6))).size == 0
    assert changes50(seq((1, 6), (-1, 3), (1, 6))).size == 0
    # but a held opposite run in between makes both later runs changes
    assert changes50(seq((1, 6), (-1, 6), (1, 6))).size == 2
    assert changes50(seq((1, 6), (-1, 6), (1, 6)), count_first=True).size == 3


def test_step_directions_use_mean_input_with_significance():
    u = np.array([1, 1, 0, 1, 0, 0, -1, -1, -1, 1, -1, 0, 1])
    d, starts = step_directions(u, DT, 0.05, 0.5)
    assert starts.tolist() == [0, 3, 6, 9, 12]
    assert d[0].tolist() == [1, 0, -1, 0, 1]  # the last, partial step is its one tick
    d, _ = step_directions(u, DT, 0.05, 1 / 3)
    assert d[0].tolist() == [1, 1, -1, 0, 1]


def test_general_step_length_and_times_use_t0():
    u = seq((0, 4), (1, 10))  # 12 ticks of lead-in
    # 100 ms steps of 6 ticks: onset at tick 12 = step 2
    np.testing.assert_allclose(strategy_changes(u, step_s=0.1, min_hold=3, count_first=True), [0.2])
    # 40 ms steps (2.4 ticks, uneven): onset is the first step whose mean is directional
    times = strategy_changes(u, step_s=0.04, min_hold=6, t0=1.0, count_first=True)
    assert times.size == 1 and 1.0 + 12 * DT - 0.04 <= times[0] <= 1.0 + 12 * DT + 0.04


@pytest.mark.parametrize("step_s", [STEP_S, ACTR_STEP_S])
def test_batched_detector_matches_the_single_run_function_and_honours_lengths(step_s):
    rng = np.random.default_rng(11)
    # piecewise-constant random steering, 60 runs of 20 s
    n, ticks = 60, 1200
    seg = rng.integers(1, 40, size=(n, 200)).cumsum(axis=1)
    vals = rng.integers(-1, 2, size=(n, 200))
    u = np.zeros((n, ticks), dtype=np.int8)
    for i in range(n):
        idx = np.searchsorted(seg[i], np.arange(ticks), side="right")
        u[i] = vals[i][np.minimum(idx, 199)]
    lengths = rng.integers(600, ticks + 1, size=n)
    counts = count_strategy_changes(u, step_s=step_s, lengths=lengths)
    times = strategy_changes_batch(u, step_s=step_s, lengths=lengths)
    for i in range(n):
        alone = strategy_changes(u[i, : lengths[i]], step_s=step_s)
        np.testing.assert_allclose(times[i], alone)
        assert counts[i] == alone.size
    assert counts.sum() > n  # the random steering does contain changes
    mask, _ = strategy_change_mask(u, step_s=step_s)
    np.testing.assert_array_equal(mask.sum(axis=1), count_strategy_changes(u, step_s=step_s))


@pytest.mark.parametrize(
    "bad",
    [np.array([0, 2, 1]), np.array([0.0, np.nan]), np.array([0.5, 1.0]), np.zeros((2, 2, 2))],
)
def test_bad_input_is_refused(bad):
    with pytest.raises(BadInput):
        count_strategy_changes(bad)


def test_bad_parameters_are_refused():
    u = seq((1, 10))
    for kw in ({"min_hold": 0}, {"significance": 0.0}, {"step_s": -1.0}, {"step_s": 0.001}):
        with pytest.raises(BadInput):
            strategy_changes(u, **kw)
    with pytest.raises(BadInput):
        strategy_changes(np.zeros((2, 30), dtype=int))
    with pytest.raises(BadInput):
        count_strategy_changes(np.zeros((2, 30), dtype=int), lengths=[5])


# ------------------------------------------------------------ SoC around changes
def test_soc_around_changes_uses_150_ms_before_and_600_ms_after():
    t = np.arange(1, 301) * DT  # ticks 1..300, as recorded
    soc = np.where(t < 2.0, 0.2, 0.9)
    soc[(t >= 2.0) & (t < 2.1)] = 0.5  # 6 samples of 0.5 right after the change
    tc = t[119]  # tick 120 = 2.0 s
    before, after = soc_around_changes(t, soc, [tc])
    assert before[0] == pytest.approx(0.2)  # ticks 111..119 (9 samples)
    assert after[0] == pytest.approx((6 * 0.5 + 31 * 0.9) / 37)  # ticks 120..156
    # a change at the first sample has no "before"; one past the end has neither
    b, a = soc_around_changes(t, soc, [t[0], 10.0])
    assert np.isnan(b).all() and not np.isnan(a[0]) and np.isnan(a[1])
    # NaN samples (the baseline's HL SoC) are skipped
    hl = np.full_like(soc, np.nan)
    assert np.isnan(mean_soc_around_changes(t, hl, [tc])).all()
    with pytest.raises(BadInput):
        soc_around_changes(t[::-1], soc, [tc])


# ---------------------------------------------------------------------- crashes
def test_crashes_from_arrays_and_frames():
    assert crashes(np.array([0, 1, 0, 0, 1])) == 2
    np.testing.assert_array_equal(crashes(np.array([[0, 1, 1], [0, 0, 0]], bool)), [2, 0])
    df = pd.DataFrame({"run_id": [1, 1, 2, 2], "crash": [True, False, False, False]})
    assert crashes(df).to_dict() == {1: 1, 2: 0}
    assert crashes(df[df.run_id == 1]) == 1
    with pytest.raises(BadInput):
        crashes(df.drop(columns="crash"))


# ------------------------------------------------- human-like and model runs
def _bot_run(level_id: str, seed: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The scripted bot with a human-like reaction delay and key noise."""
    from soclab.experiment.bot import LookAheadBot
    from soclab.levels.engine import Engine
    from soclab.levels.registry import load_level

    level = load_level(level_id)
    eng = Engine(level, 1)
    obs = eng.reset([seed])
    bot = LookAheadBot(1, reaction_ticks=15, noise=0.03, seed=seed)
    inputs, crash = [], []
    while True:
        res = eng.step(bot.act(obs))
        obs = eng.observe()
        inputs.append(int(res.input[0]))
        crash.append(bool(res.crash[0]))
        if res.terminated[0] or res.truncated[0]:
            return np.array(inputs), np.array(crash), int(eng.crashes[0])


def test_same_function_on_a_recorded_human_like_run(tmp_path):
    from soclab.data import read
    from soclab.data.recorder import Recorder

    u, crash, n_crash = _bot_run("b_obstacles_left_center", 4)
    db = f"sqlite:///{tmp_path / 'bot.sqlite'}"
    with Recorder(db) as rec:
        sid = rec.start_session("P042", kind="human", mode="pilot", master_seed=1)
        rid = rec.start_run(sid, "b_obstacles_left_center", "x" * 8, seed=4, order=0)
        ticks = np.arange(1, u.size + 1)
        rec.record_frames(
            rid,
            tick=ticks,
            t=ticks * DT,
            x=0.0 * ticks,
            y=0.0 * ticks,
            input=u,
            drift=0.0,
            crash=crash,
        )
        rec.end_run(rid)
        rec.end_session(sid)
    frames = read.frames(db=db)
    times = strategy_changes(frames)
    # the same changes as on the raw array, on the frames' clock (first tick at t = DT)
    np.testing.assert_allclose(times, strategy_changes(u, t0=DT))
    # the obstacles force the bot off the centre line at least once (its first held run,
    # not counted); the same seed, the same changes
    first_too = strategy_changes(frames, count_first=True)
    assert first_too.size >= 1 and times.size == first_too.size - 1
    np.testing.assert_allclose(times, first_too[1:])
    assert times.size == strategy_changes(_bot_run("b_obstacles_left_center", 4)[0]).size
    assert crashes(frames) == n_crash == int(crash.sum())
    by_run = measures_by_run(frames)
    assert by_run.loc[0, "strategy_changes"] == times.size


@pytest.mark.slow
def test_same_function_on_a_soclab_play_bot_session(tmp_path):
    from soclab.data import read

    level = tmp_path / "lv.toml"
    level.write_text(
        '[level]\nid = "short"\nlength = 900\n'
        "[walls]\nleft = [[250, 0], [250, 900]]\nright = [[550, 0], [550, 900]]\n"
        "[[obstacles]]\nx = 400\ny = 600\nr = 25\n"
    )
    db = f"sqlite:///{tmp_path / 'play.sqlite'}"
    cmd = [sys.executable, "-m", "soclab.cli.main", "--db", db, "play", "--participant", "P003",
           "--pilot", "--agent", "bot", "--levels", str(level), "--no-practice",
           "--break-seconds", "0", "--fast"]  # fmt: skip
    env = {"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "PATH": "/usr/bin:/bin"}
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    frames = read.frames(db=db)
    m = run_measures(frames, change_kw={"count_first": True})
    assert m["crashes"] == 0 and m["strategy_changes"] >= 1  # it steers round the obstacle
    np.testing.assert_allclose(
        strategy_changes(frames), strategy_changes(frames["input"].to_numpy(), t0=DT)
    )


def test_same_function_on_a_recorded_model_run(tmp_path):
    from soclab.data import read
    from soclab.data.recorder import Recorder
    from soclab.experiment.model_recording import record_simulation
    from soclab.levels.registry import load_level
    from soclab.model.params import ModelParams
    from soclab.model.simulation import simulate

    level = load_level("b_obstacles_left_center")
    res = simulate(
        level,
        ModelParams.full(k=0.5, threshold=0.5),
        [7],
        record_internals=True,
        record_frames=True,
    )
    n = int(res.ticks[0])
    u = res.traces["input"][:n, 0]
    ll = res.traces["ll_soc"][:n, 0]
    t = np.arange(1, n + 1) * DT
    db = f"sqlite:///{tmp_path / 'model.sqlite'}"
    with Recorder(db) as rec:
        (rid,) = record_simulation(rec, level, res)
    frames, mframes = read.frames(rid, db=db), read.model_frames(rid, db=db)
    m = run_measures(frames, mframes)
    times = strategy_changes(u, t0=DT, count_first=True)
    m = run_measures(frames, mframes, change_kw={"count_first": True})
    assert m["strategy_changes"] == times.size >= 1  # one obstacle formation to pass
    assert run_measures(frames, mframes)["strategy_changes"] == times.size - 1
    assert m["crashes"] == int(res.crashes[0])
    before, after = mean_soc_around_changes(t, ll, times)
    assert m["ll_soc_before"] == pytest.approx(before)
    assert m["ll_soc_after"] == pytest.approx(after)
    assert m["mean_ll_soc"] == pytest.approx(res.mean_ll_soc[0])
    # the batched counter on simulate's (ticks, N) trace agrees
    n_first = count_strategy_changes(res.traces["input"].T, lengths=res.ticks, count_first=True)
    assert n_first[0] == times.size


# ------------------------------------------------------------- drift response
def _zones(*y0s: float):
    from types import SimpleNamespace

    return SimpleNamespace(drift=[SimpleNamespace(y0=y0) for y0 in y0s])


def test_drift_response_is_the_peak_excursion_in_the_window_after_zone_entry():
    from soclab.analysis.drift_response import drift_response

    ticks = 120
    y = np.arange(ticks, dtype=float)[None, :].repeat(3, axis=0)  # 1 px of y per tick
    x = np.full((3, ticks), 400.0)
    # run 0: drift from tick 20 on carries the ship 1 px/tick for 10 ticks, then back
    x[0, 20:30] = 400.0 - np.arange(1, 11)
    x[0, 30:40] = 390.0 + np.arange(1, 11)
    # run 1: the same excursion but 2 px/tick; a much later excursion is outside the window
    x[1, 20:30] = 400.0 + 2 * np.arange(1, 11)
    x[1, 30:] = 420.0
    x[1, 100:] = 480.0
    # run 2: a crash at tick 25 (put back to the middle) cuts the window there
    x[2, 20:25] = 400.0 - np.arange(1, 6)
    x[2, 25:] = 300.0
    crashed = np.zeros((3, ticks), dtype=bool)
    crashed[2, 25] = True
    win = 45 * DT  # 45 ticks
    out = drift_response(x, y, _zones(20.0, 200.0), win, crashed=crashed)
    assert out.shape == (3, 2)
    np.testing.assert_allclose(out[:, 0], [10.0, 20.0, 5.0])
    assert np.isnan(out[:, 1]).all()  # never entered
    # a run that ends before its window is over uses the ticks it played; none -> NaN
    short = drift_response(x, y, _zones(20.0), win, lengths=[25, 120, 20])[:, 0]
    np.testing.assert_allclose(short[:2], [5.0, 20.0])
    assert np.isnan(short[2])
    # one run as 1-D, and a level without drift
    assert drift_response(x[0], y[0], _zones(20.0), win)[0, 0] == 10.0
    assert drift_response(x, y, _zones(), win).shape == (3, 0)
    with pytest.raises(BadInput):
        drift_response(x, y[:, :10], _zones(20.0))


def test_drift_response_of_a_frames_table_equals_the_array_form():
    from soclab.analysis.drift_response import drift_response, drift_response_frames

    ticks = 80
    x = 400.0 + np.concatenate(
        [np.zeros(30), -np.arange(1, 11), -10 + np.arange(1, 11), np.zeros(30)]
    )
    frames = pd.DataFrame(
        {"tick": np.arange(ticks)[::-1], "x": x[::-1], "y": np.arange(ticks)[::-1] * 3.0}
    )
    frames["crash"] = False
    got = drift_response_frames(frames, _zones(90.0))
    want = drift_response(x, np.arange(ticks) * 3.0, _zones(90.0))[0]
    np.testing.assert_array_equal(got, want)
    assert got[0] == 10.0


# ------------------------------------- SoC around the model's monitor-triggered selections
def test_soc_around_monitor_selections_on_a_constructed_run():
    from soclab.analysis.measures import monitor_selection_ticks, soc_around_monitor_selections

    tick = np.arange(1, 301)
    soc = np.where(tick < 120, 0.2, 0.8)
    events = [
        {"kind": "strategy_selected", "tick": 30, "reason": "situation"},
        {"kind": "action_field_rebuilt", "tick": 60},
        {"kind": "strategy_selected", "tick": 120, "reason": "monitor"},
        {"kind": "strategy_selected", "tick": 200, "reason": "regenerate"},
    ]
    assert monitor_selection_ticks(events).tolist() == [120]
    assert monitor_selection_ticks(events, reasons=("situation", "monitor")).tolist() == [30, 120]
    before, after = soc_around_monitor_selections(tick, soc, events)
    # 150 ms = 9 ticks before (111..119), 600 ms = 37 ticks from the selection (120..156)
    assert before.tolist() == [pytest.approx(0.2)] and after.tolist() == [pytest.approx(0.8)]
    # the events table of the database: reason in the payload
    df = pd.DataFrame(
        {
            "kind": [e["kind"] for e in events],
            "tick": [e["tick"] for e in events],
            "payload": [{"reason": e.get("reason")} for e in events],
        }
    )
    assert monitor_selection_ticks(df).tolist() == [120]
    with pytest.raises(BadInput):
        monitor_selection_ticks(df.drop(columns="payload"))


def test_soc_around_monitor_selections_on_a_model_run(tmp_path):
    """On a recorded model run the database path gives what the in-memory path gives,
    and HL SoC is below the threshold before each monitor-triggered selection."""
    from soclab.analysis.measures import monitor_selection_ticks, soc_around_monitor_selections
    from soclab.data import read
    from soclab.data.recorder import Recorder
    from soclab.experiment.model_recording import record_simulation
    from soclab.levels.registry import load_level
    from soclab.model.params import ModelParams
    from soclab.model.simulation import simulate

    level = load_level("c")  # stochastic drift: monitoring fires
    res = simulate(
        level,
        ModelParams.full(k=0.5, threshold=0.7),
        [3],
        record_internals=True,
        record_frames=True,
    )
    n = int(res.ticks[0])
    tick = np.arange(1, n + 1)
    hl = res.traces["hl_soc"][:n, 0]
    ticks = monitor_selection_ticks(res.events[0])
    assert ticks.size >= 1
    b, a = soc_around_monitor_selections(tick, hl, res.events[0])
    assert b.size == ticks.size and np.all(b[np.isfinite(b)] < 1.0)
    db = f"sqlite:///{tmp_path / 'model.sqlite'}"
    with Recorder(db) as rec:
        (rid,) = record_simulation(rec, level, res)
    frames, mframes = read.frames(rid, db=db), read.model_frames(rid, db=db)
    ev = read.events(rid, db=db)
    np.testing.assert_array_equal(monitor_selection_ticks(ev), ticks)
    m = run_measures(frames, mframes, events=ev)
    assert m["monitor_selections"] == ticks.size
    assert m["hl_soc_before_monitor"] == pytest.approx(float(np.nanmean(b)))
    assert m["hl_soc_after_monitor"] == pytest.approx(float(np.nanmean(a)))
    by_run = measures_by_run(frames, mframes, events=ev)
    assert by_run.loc[0, "monitor_selections"] == ticks.size
