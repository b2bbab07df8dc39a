"""The engine contract (docs/design.md §1, §3): determinism, batch invariance, crashes, drift, probes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from soclab.common.clock import DT
from soclab.experiment.bot import LookAheadBot
from soclab.levels.engine import Engine
from soclab.levels.level import MARKER_CODES
from soclab.levels.registry import PAPER_LEVELS, load_level

from tests.levelkit import make_level


def run(engine: Engine, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Step through an action matrix (ticks x ships); return stacked traces."""
    xs, drifts, crashes = [], [], []
    for a in actions:
        res = engine.step(a)
        xs.append(res.x.copy())
        drifts.append(res.drift.copy())
        crashes.append(res.crash.copy())
        if engine.done.all():
            break
    return {"x": np.array(xs), "drift": np.array(drifts), "crash": np.array(crashes)}


def random_actions(ticks: int, n: int, seed: int) -> np.ndarray:
    return np.random.Generator(np.random.PCG64(seed)).integers(-1, 2, size=(ticks, n))


def test_same_seed_and_actions_give_bit_identical_frames():
    level = load_level("c")
    acts = random_actions(1600, 1, 7)
    a, b = Engine(level, 1), Engine(level, 1)
    a.reset([17])
    b.reset([17])
    ra, rb = run(a, acts), run(b, acts)
    assert np.array_equal(ra["x"], rb["x"]) and np.array_equal(ra["drift"], rb["drift"])


def test_different_seeds_give_different_stochastic_drift():
    level = load_level("c")
    e = Engine(level, 2)
    e.reset([1, 2])
    r = run(e, np.zeros((1600, 2), dtype=int))
    zone = r["drift"][:, 0] != 0
    assert zone.sum() > 300
    assert not np.array_equal(r["drift"][:, 0], r["drift"][:, 1])
    # Piecewise constant with both directions and strengths within the zone's range.
    vals = np.unique(r["drift"][zone, 0])
    assert np.all((np.abs(vals) >= 30) & (np.abs(vals) <= 90))
    assert (vals < 0).any() and (vals > 0).any()


def test_trajectory_is_the_same_alone_or_among_999_others():
    level = load_level("c")
    acts = random_actions(1600, 1000, 3)
    seeds = list(range(100, 1100))
    big = Engine(level, 1000)
    big.reset(seeds)
    rb = run(big, acts)
    for i in (0, 1, 537, 999):
        one = Engine(level, 1)
        one.reset([seeds[i]])
        r1 = run(one, acts[:, i : i + 1])
        assert np.array_equal(r1["x"][:, 0], rb["x"][:, i])
        assert np.array_equal(r1["drift"][:, 0], rb["drift"][:, i])
        assert np.array_equal(r1["crash"][:, 0], rb["crash"][:, i])


def test_a_ship_steering_into_a_wall_crashes_once_per_100px_and_is_reset_to_the_middle():
    level = make_level()
    e = Engine(level, 1)
    e.reset([0])
    crash_ticks, crash_y = [], []
    while not e.done[0]:
        res = e.step([1])  # hold right into the right wall
        if res.crash[0]:
            crash_ticks.append(res.tick)
            crash_y.append(float(res.y[0]))
            assert res.x[0] == pytest.approx(400.0)  # corridor middle
            assert res.suspended[0]
    # The first crash: the hull's right edge (x + 9) reaches the wall at 550.
    first_possible = int(np.ceil((550 - 9 - 400) / (level.steer_speed * DT)))
    assert crash_ticks[0] == first_possible
    # Each reset puts it back at 400; holding right it meets the wall again after
    # the same 71 ticks (213 px of descent, past the 100 px suspension): one crash each time.
    assert np.all(np.diff(crash_ticks) == first_possible)
    assert np.all(np.diff(crash_y) >= level.suspend_after_crash)
    assert len(crash_ticks) == int(np.ceil((level.length - level.start_y) / 3)) // first_possible


def test_collisions_are_suspended_for_100px_after_a_crash():
    # Walls so narrow that the ship is always touching one: it must crash exactly
    # every 100 px, never in between.
    level = make_level(
        walls={"left": [[385, 0], [385, 2000]], "right": [[413, 0], [413, 2000]]},
        ship={"start_x": 400},
    )
    e = Engine(level, 1)
    e.reset([0])
    ys = []
    while not e.done[0]:
        res = e.step([0])
        if res.crash[0]:
            ys.append(float(res.y[0]))
    assert np.allclose(
        np.diff(ys), 102.0
    )  # first tick at or past 100 px of descent (3 px per tick)


def test_passive_ship_crashes_in_levels_that_punish_passivity_and_bot_finishes_all():
    for level_id in PAPER_LEVELS:
        level = load_level(level_id)
        n = 8
        passive, bot_engine = Engine(level, n), Engine(level, n)
        passive.reset(list(range(n)))
        obs = bot_engine.reset(list(range(n)))
        bot = LookAheadBot(n, reaction_ticks=12, noise=0.01, seed=5)
        while not bot_engine.done.all():
            passive.step(np.zeros(n, dtype=int))
            bot_engine.step(bot.act(obs))
            obs = bot_engine.observe()
        assert passive.crashes.min() >= 1, level_id
        assert bot_engine.crashes.mean() <= 0.5, (level_id, bot_engine.crashes)
        assert np.all(bot_engine.y >= level.length)


def test_observation_never_contains_the_drift():
    level = load_level("d")
    e = Engine(level, 1)
    e.reset([0])
    fields = {f.name for f in dataclasses.fields(e.observe())}
    assert not any("drift" in name for name in fields)
    # Unmarked zones look like no zone at all.
    while e.y[0] < 1500:
        e.step([0])
    assert not e.observe().marker.any()


def test_marked_zone_is_visible_before_the_ship_enters_it():
    level = load_level("a")
    e = Engine(level, 1)
    e.reset([0])
    zone = level.drift[0]
    while e.y[0] + level.fov < zone.y0 - 5:
        e.step([0])
        assert not e.observe().marker.any()
    while e.y[0] + level.fov < zone.y0 + 30:
        e.step([0])
    obs = e.observe()
    assert e.y[0] < zone.y0 and (obs.marker == 1).any()


def test_observed_markers_are_those_of_the_zone_containing_each_row():
    """At and around every zone edge (adjacent zones, a gap, an unmarked zone) each row
    reads the marker of the zone with y0 <= y < y1, and 0 outside every zone."""
    zones = [(400, 700, "yellow"), (700, 900, "red"), (1000, 1200, "none"), (1300, 1500, "purple")]
    level = make_level(
        drift=[
            {"y0": a, "y1": b, "kind": "uniform", "direction": "left", "strength": 30, "marker": m}
            for a, b, m in zones
        ]
    )
    e = Engine(level, 1)
    e.reset([0])
    edges = sorted({y for a, b, _ in zones for y in (a, b)})
    probe_y = sorted({y + d for y in edges for d in (-1e-9, 0.0, 1e-9, -3.0, 3.0)} | {0.0, 1900.0})
    for y in probe_y:
        e.y = np.array([y - e.rows_dy[0]])  # the first observed row lies exactly at y
        rows = e.y[0] + e.rows_dy
        want = [next((MARKER_CODES.get(m, 0) for a, b, m in zones if a <= r < b), 0) for r in rows]
        np.testing.assert_array_equal(e.observe().marker[0], want)


def test_probes_fall_due_once_at_their_position():
    level = load_level("a")
    e = Engine(level, 1)
    e.reset([0])
    due = []
    while not e.done[0]:
        res = e.step([0])
        if res.probe[0] >= 0:
            due.append((int(res.probe[0]), float(res.y[0])))
    assert [p for p, _ in due] == list(range(len(level.probes)))
    for (_, y), probe in zip(due, level.probes, strict=True):
        assert probe.y <= y < probe.y + level.descent_speed * DT + 1e-9


def test_termination_at_level_end_and_truncation_at_time_limit():
    level = make_level(level={"length": 600, "time_limit": 1.0})
    e = Engine(level, 1)
    e.reset([0])
    while not e.done[0]:
        res = e.step([0])
    assert res.truncated[0] and not res.terminated[0] and res.tick == 60
    level = make_level(level={"length": 600})
    e = Engine(level, 1)
    e.reset([0])
    while not e.done[0]:
        res = e.step([0])
    assert res.terminated[0] and res.y[0] >= 600


def test_input_noise_scales_steering_only_when_enabled():
    noise = {"enabled": True, "segments": [[0, 0.5]]}
    level = make_level(input_noise=noise)
    on, off = Engine(level, 1), Engine(level, 1, input_noise=False)
    on.reset([0])
    off.reset([0])
    on.step([1])
    off.step([1])
    assert on.x[0] - 400 == pytest.approx(0.5 * (off.x[0] - 400))


def test_zone_enter_and_leave_events():
    level = load_level("d")
    e = Engine(level, 1)
    e.reset([0])
    changes = []
    while not e.done[0]:
        res = e.step([0])
        if res.zone_changed[0]:
            changes.append((int(res.zone[0]), float(res.y[0])))
    assert [z for z, _ in changes] == [0, -1]
    assert changes[0][1] == pytest.approx(level.drift[0].y0, abs=3)


def test_bad_actions_are_refused():
    e = Engine(load_level("a"), 2)
    e.reset([0, 1])
    with pytest.raises(ValueError):
        e.step([2, 0])
    with pytest.raises(ValueError):
        e.step([0])


# ----------------------------------------------------------- stochastic input noise
WIDE = {"left": [[5, 0], [5, 2000]], "right": [[795, 0], [795, 2000]]}


def noisy_level(level: str | None = "strong", **noise):
    """A wide, empty level (no crash within 60 ticks of steering) with input noise."""
    table = {"level": level} if level else {}
    table.update(noise)
    return make_level(input_noise=table, walls=WIDE)


def steer_displacements(engine: Engine, ticks: int, action: int = 1) -> np.ndarray:
    """Per-tick lateral moves (ticks x ships) while holding ``action`` (no walls hit)."""
    out, x = [], engine.x.copy()
    for _ in range(ticks):
        engine.step(np.full(engine.n, action))
        out.append(engine.x - x)
        x = engine.x.copy()
    return np.array(out)


def test_noise_presets_parse_and_only_noisy_levels_change_their_hash():
    from soclab.levels.level import NOISE_PRESETS

    plain = make_level(walls=WIDE)
    weak, strong = noisy_level("weak"), noisy_level("strong")
    assert (weak.input_noise_sd, strong.input_noise_sd) == (NOISE_PRESETS["weak"], 0.3)
    assert weak.input_noise_enabled and strong.input_noise_enabled  # a preset switches it on
    assert "sd" not in plain.canonical()["input_noise"]
    assert len({plain.content_hash, weak.content_hash, strong.content_hash}) == 3
    assert noisy_level("none").content_hash == plain.content_hash
    assert noisy_level(None, sd=0.3).content_hash == strong.content_hash
    assert noisy_level(None, sd=0.3, tau=0.5).content_hash != strong.content_hash


@pytest.mark.parametrize(
    "noise, field",
    [
        ({"level": "loud"}, "input_noise.level"),
        ({"level": "weak", "sd": 0.1}, "input_noise.sd"),
        ({"sd": -0.1}, "input_noise.sd"),
        ({"sd": 0.1, "tau": -1}, "input_noise.tau"),
        ({"levle": "weak"}, "input_noise.levle"),
    ],
)
def test_bad_noise_fields_name_the_field(noise, field):
    from soclab.common.errors import BadInput

    with pytest.raises(BadInput, match=f"<test>: field '{field}'"):
        make_level(input_noise=noise)


def test_stochastic_noise_is_seeded_per_ship_and_the_same_in_any_batch():
    level = noisy_level("strong")
    seeds = list(range(40, 1040))
    big = Engine(level, 1000)
    big.reset(seeds)
    acts = random_actions(600, 1000, 11)
    rb = run(big, acts)
    for i in (0, 421, 999):
        one = Engine(level, 1)
        one.reset([seeds[i]])
        assert np.array_equal(run(one, acts[:, i : i + 1])["x"][:, 0], rb["x"][:, i])
    # Same seed, same run; another seed, another run.
    assert np.array_equal(rb["x"][:, 0], run(_reset(level, seeds[0]), acts[:, :1])["x"][:, 0])
    two = Engine(level, 2)
    two.reset([5, 6])
    moves = steer_displacements(two, 200)
    assert not np.array_equal(moves[:, 0], moves[:, 1])


def _reset(level, seed) -> Engine:
    e = Engine(level, 1)
    e.reset([seed])
    return e


def test_noise_strength_matches_its_preset_and_acts_only_on_steering():
    base = DT * 120.0  # px per tick of a full steering input
    for preset, sd in (("weak", 0.1), ("strong", 0.3)):
        e = Engine(noisy_level(preset), 200)
        e.reset(list(range(200)))
        m = steer_displacements(e, 60) / base  # the realised modifiers
        assert m.mean() == pytest.approx(1.0, abs=0.02)
        assert m.std() == pytest.approx(sd, rel=0.15)
        # correlated over ticks (tau = 0.25 s), so a player can feel it
        lag = np.corrcoef(m[:-1].ravel(), m[1:].ravel())[0, 1]
        assert lag > 0.8
    # No input, no noise: a passive ship moves exactly as on the plain level.
    e, plain = Engine(noisy_level("strong"), 3), Engine(make_level(walls=WIDE), 3)
    e.reset([1, 2, 3])
    plain.reset([1, 2, 3])
    assert np.array_equal(steer_displacements(e, 100, 0), steer_displacements(plain, 100, 0))
    # Switched off by the engine flag, steering is exact again.
    off = Engine(noisy_level("strong"), 1, input_noise=False)
    off.reset([0])
    assert np.allclose(steer_displacements(off, 30), base)


def test_white_noise_with_tau_zero_is_independent_per_tick():
    e = Engine(noisy_level(None, sd=0.3, tau=0.0), 100)
    e.reset(list(range(100)))
    m = steer_displacements(e, 60) / (DT * 120.0)
    assert abs(np.corrcoef(m[:-1].ravel(), m[1:].ravel())[0, 1]) < 0.05


def test_reset_twice_with_one_seedsequence_meets_the_same_disturbance():
    level = load_level("c")
    ss = np.random.SeedSequence(99)
    e = Engine(level, 1)
    e.reset([ss])
    first = run(e, np.zeros((1600, 1), dtype=int))["drift"]
    e.reset([ss])
    assert np.array_equal(run(e, np.zeros((1600, 1), dtype=int))["drift"], first)


def test_a_noisy_run_replays_bit_exactly_from_level_seed_and_inputs():
    from soclab.analysis.replay.verify import resimulate
    from soclab.data.columns import frames_checksum

    level = make_level(
        input_noise={"level": "strong"},
        drift=[{"y0": 300, "y1": 1500, "direction": "left", "strength": 60}],
    )
    e = Engine(level, 1)
    obs = e.reset([2024])
    bot = LookAheadBot(1, reaction_ticks=6, noise=0.0, seed=1)
    inputs, xs = [], []
    while not e.done[0]:
        u = bot.act(obs)
        e.step(u)
        obs = e.observe()
        inputs.append(int(u[0]))
        xs.append(float(e.x[0]))
    again = resimulate(level, 2024, inputs)
    assert np.array_equal(again["x"], np.array(xs))
    assert frames_checksum(again) == frames_checksum(resimulate(level, 2024, inputs))
    # the noise mattered: without it the same inputs end elsewhere
    calm = resimulate(
        make_level(drift=[{"y0": 300, "y1": 1500, "direction": "left", "strength": 60}]),
        2024,
        inputs,
    )
    assert not np.array_equal(calm["x"], again["x"])
