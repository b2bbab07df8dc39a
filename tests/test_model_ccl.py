"""CCL: HL SoC (eq. 7), production timing, marked-zone bias, monitoring window, memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from soclab.common.clock import DT
from soclab.common.errors import BadInput
from soclab.levels.engine import Engine
from soclab.levels.format import parse_level
from soclab.levels.registry import load_level
from soclab.model.agent import SoCAgent
from soclab.model.memory import STRATEGY_CODES, load_memory
from soclab.model.monitoring import hl_soc_update, monitor_triggers
from soclab.model.params import ModelParams
from soclab.model.perception import FORMATION_NAMES
from soclab.model.simulation import simulate

FULL = ModelParams.full(k=0.5, threshold=0.5)


def corridor(**extra) -> dict:
    data = {
        "level": {"id": "t_ccl", "length": 3000},
        "walls": {"left": [[250, 0], [250, 3000]], "right": [[550, 0], [550, 3000]]},
    }
    data.update(extra)
    return data


def test_hl_soc_update_steps_by_tenths() -> None:
    hl = np.array([50, 50, 50, 0, 100, 36])  # hundredths
    ll = np.array([0.9, 0.45, 0.3, 0.0, 1.0, 0.2])
    # LL > HL: +0.1; HL-0.1 <= LL <= HL: hold; LL < HL-0.1: -0.1; clipped to [0, 1]
    np.testing.assert_array_equal(hl_soc_update(hl, ll), [60, 50, 40, 0, 100, 26])


def test_eq7_against_the_paper() -> None:
    """HL_t = HL_{t-1} + 1/10 if LL_t > HL_{t-1}; - 1/10 if LL_t < HL_{t-1} - 1/10; else
    unchanged, step by step for a long random LL sequence (clipped to [0, 1])."""
    rng = np.random.default_rng(7)
    ll = np.clip(np.cumsum(rng.normal(0, 0.15, 400)) * 0.2 + 0.5, 0, 1)
    hl_ref, units = 0.5, np.array([50])
    for v in ll:
        if v > hl_ref:
            hl_ref = min(hl_ref + 0.1, 1.0)
        elif v < hl_ref - 0.1:
            hl_ref = max(hl_ref - 0.1, 0.0)
        hl_ref = round(hl_ref, 12)  # HL SoC takes the values k/10 exactly
        units = hl_soc_update(units, np.array([v]))
        assert units[0] / 100 == pytest.approx(hl_ref, abs=1e-9)


def test_monitoring_needs_low_soc_and_the_300ms_window() -> None:
    fire = monitor_triggers(
        np.array([0.2, 0.2, 0.6]), np.array([0.5, 0.5, 0.5]), np.array([0.25, 0.3, 1.0]), 0.3
    )
    np.testing.assert_array_equal(fire, [False, True, False])


def test_hl_soc_moves_in_steps_of_a_tenth_every_50ms() -> None:
    """Eq. 7 alone (COMPAS's boost and penalty off): steps of exactly 0.1 on cycles."""
    lv = load_level("c")  # stochastic drift: HL SoC goes up and down
    r = simulate(lv, FULL.without_compas_ccl(), [3], record_internals=True)
    hl = r.traces["hl_soc"][:, 0]
    assert np.all((hl >= 0) & (hl <= 1))
    steps = np.diff(hl)
    changed = np.flatnonzero(np.abs(steps) > 1e-12)
    assert changed.size > 4, "the stochastic level must move HL SoC"
    np.testing.assert_allclose(np.abs(steps[changed]), 0.1, atol=1e-12)
    # changes happen only on production cycles: consecutive changes >= 3 ticks apart
    assert np.all(np.diff(changed) % 3 == 0)
    assert np.all(np.diff(changed) >= 3)


def test_new_situation_changes_goal_only_after_production_cycles() -> None:
    """An obstacle coming into view changes the CCL goal >= 100 ms later, never at once."""
    lv = parse_level(corridor(obstacles=[{"x": 400, "y": 1500, "r": 25}]))
    for offset in range(3):  # every phase of the 50 ms cycle relative to the sighting
        eng = Engine(lv, 1)
        obs = eng.reset([offset])
        agent = SoCAgent(lv, FULL, [offset])
        agent.reset(obs)
        for _ in range(offset):  # shift the cycle phase
            agent.act(obs)
            obs = eng.observe()
        seen = None
        changed = None
        goal = None
        while changed is None:
            if seen is None and obs.obstacle_mask.any():
                seen = obs.tick
                goal = agent.ccl.goal_x.copy()
            agent.act(obs)
            if seen is not None and agent.ccl.goal_x[0] != goal[0]:
                changed = obs.tick
            res = eng.step(np.zeros(1, dtype=np.int64))  # keep the ship still
            obs = eng.observe()
            assert not res.terminated[0]
        assert (changed - seen) * DT >= 0.1 - 1e-9
        assert changed > seen
        assert agent.ccl.strategy[0] in (STRATEGY_CODES["aO"], STRATEGY_CODES["Oa"])


def test_marked_zone_sets_compensation_bias_before_drift_is_felt() -> None:
    lv = load_level("a")  # yellow (weak) zone from y = 1200
    r = simulate(lv, FULL, [0], record_internals=True, record_frames=True)
    bias = r.traces["bias"][:, 0]
    drift = r.frames["drift"][:, 0]
    y = r.frames["y"][:, 0]
    first_bias = int(np.argmax(bias == 1))
    assert bias[first_bias] == 1, "a weak compensation bias must be selected"
    first_drift = int(np.argmax(drift != 0))
    assert first_bias < first_drift
    assert y[first_bias] < 1200
    assert any(
        e["kind"] == "strategy_selected" and e["bias"] == "weak" and e["tick"] <= first_bias + 1
        for e in r.events[0]
    )


def stochastic_level() -> dict:
    return corridor(
        drift=[
            {
                "y0": 600,
                "y1": 2800,
                "kind": "stochastic",
                "strength": [60, 120],
                "segment_min": 40,
                "segment_max": 120,
                "marker": "purple",
            }
        ]
    )


def test_low_hl_soc_switches_strategy_but_not_again_within_300ms() -> None:
    lv = parse_level(stochastic_level())
    params = ModelParams.full(k=0.5, threshold=0.7)
    r = simulate(lv, params, list(range(5)), record_internals=True)
    n_monitor = 0
    for i in range(5):
        sel = r.events[i]
        ticks = [e["tick"] for e in sel if e["kind"] == "strategy_selected"]
        reasons = [e["reason"] for e in sel if e["kind"] == "strategy_selected"]
        hl = r.traces["hl_soc"][:, i]
        explained = {e["tick"] for e in sel if e["kind"] == "disturbance_assumed"}
        for j in range(1, len(ticks)):
            if reasons[j] == "monitor":
                n_monitor += 1
                # selected because HL SoC had fallen below the threshold when the
                # monitoring production fired, two cycles (6 ticks) before the goal
                # was set, or three (9) when explain-soc came between (2 cycles
                # before the goal); the event's tick is the engine tick after that act()
                back = 9 if ticks[j] - 6 in explained else 6
                assert hl[ticks[j] - 1 - back] < 0.7
                # ... and never within 300 ms of the previous selection
                assert (ticks[j] - ticks[j - 1]) * DT >= 0.3 - 1e-9
    assert n_monitor >= 3, "low HL SoC must trigger strategy changes"


def test_high_threshold_switches_more_than_low() -> None:
    lv = parse_level(stochastic_level())
    hi = simulate(lv, ModelParams.full(k=0.5, threshold=0.7), list(range(6)))
    lo = simulate(lv, ModelParams.full(k=0.5, threshold=0.1), list(range(6)))
    assert hi.strategy_selections.sum() > lo.strategy_selections.sum()


def test_action_field_is_ordered_by_reliability() -> None:
    lv = parse_level(
        corridor(obstacles=[{"x": 300, "y": 900, "r": 25}, {"x": 400, "y": 900, "r": 25}])
    )
    r = simulate(lv, FULL.replace(retrieval_noise=0.0), [0])
    rebuilt = [e for e in r.events[0] if e["kind"] == "action_field_rebuilt"]
    pair = [e for e in rebuilt if e["formation"] == "oo-"]
    assert pair and pair[0]["field"][:2] == ["OOa", "a"]
    assert all(len(e["field"]) <= 3 for e in rebuilt)
    chosen = [e for e in r.events[0] if e["kind"] == "strategy_selected"]
    assert any(e["strategy"] == "OOa" for e in chosen)
    assert r.crashes[0] == 0


def test_memory_resolves_specific_chunks_and_rejects_bad_files(tmp_path: Path) -> None:
    mem = load_memory()
    f = FORMATION_NAMES.index("-o-")
    # position-specific chunk (0.9) beats the general one (0.8)
    assert mem.reliability[f, 0, 0, STRATEGY_CODES["aO"]] == 0.9
    assert mem.reliability[f, 0, 1, STRATEGY_CODES["aO"]] == 0.8
    bad = tmp_path / "m.toml"
    bad.write_text('[[chunk]]\nformation = "---"\nstrategy = "fly"\nreliability = 0.5\n')
    with pytest.raises(BadInput, match="unknown strategy 'fly'"):
        load_memory(bad)
    bad.write_text('[[chunk]]\nformation = "x"\nstrategy = "a"\nreliability = 0.5\n')
    with pytest.raises(BadInput, match="chunk\\[0\\].formation"):
        load_memory(bad)
    bad.write_text('[[chunk]]\nstrategy = "a"\nreliability = 1.5\n')
    with pytest.raises(BadInput, match="reliability"):
        load_memory(bad)


# ------------------------------------------- COMPAS's HL SoC dynamics and explanation
def _selection_rows(events: list[dict], reason: str | None = None) -> list[int]:
    """Trace rows (tick - 1) at which a strategy's goal was set."""
    return [
        e["tick"] - 1
        for e in events
        if e["kind"] == "strategy_selected" and (reason is None or e["reason"] == reason)
    ]


def test_boost_penalty_and_escalation_as_functions() -> None:
    from soclab.model.monitoring import (
        depletion_penalty,
        escalate_disturbance,
        selection_boost,
    )

    # COMPAS select-strategy-N: + soc_boost x threshold (2 x 0.3 = 0.6), at most 1
    np.testing.assert_array_equal(
        selection_boost(np.array([20, 50]), np.array([60, 60])), [80, 100]
    )
    # COMPAS select-strategy-no-left: - 0.14, at least 0
    np.testing.assert_array_equal(depletion_penalty(np.array([30, 10]), 14), [16, 0])
    # COMPAS low-soc-*-disturbance: none -> weak -> medium -> strong -> stochastic (stays)
    np.testing.assert_array_equal(escalate_disturbance(np.arange(5)), [1, 2, 3, 4, 4])
    assert ModelParams.full().without_compas_ccl().soc_boost == 0.0
    for bad in ({"soc_boost": -1.0}, {"depletion_penalty": 2.0}, {"escalate_disturbance": 1}):
        with pytest.raises(BadInput, match=next(iter(bad))):
            ModelParams.full(**bad)


def test_selection_boost_raises_hl_soc_after_a_selection() -> None:
    """Each selection adds soc_boost x threshold to HL SoC (COMPAS); without the boost a
    selection moves HL SoC by eq. 7 alone (at most 0.1)."""
    lv = load_level("d")  # unmarked drift: HL SoC falls and monitoring fires
    p = ModelParams.full(k=0.5, threshold=0.3).without_noise()
    on = simulate(lv, p, [1], record_internals=True)
    off = simulate(lv, p.replace(soc_boost=0.0), [1], record_internals=True)
    hl = on.traces["hl_soc"][:, 0]
    rows = _selection_rows(on.events[0], "monitor")
    assert rows, "monitoring must fire in level d"
    for r in rows:
        # +0.6 (2 x 0.3) on top of eq. 7's step of at most -0.1, or up to full control
        assert hl[r] - hl[r - 1] >= min(0.5, 1.0 - hl[r - 1]) - 1e-9, (r, hl[r - 1], hl[r])
    hl_off = off.traces["hl_soc"][:, 0]
    rows_off = _selection_rows(off.events[0], "monitor")
    assert rows_off
    assert all(abs(hl_off[r] - hl_off[r - 1]) <= 0.1 + 1e-9 for r in rows_off)
    assert np.max(np.abs(np.diff(hl_off))) <= 0.1 + 1e-9


def test_depletion_penalty_lowers_hl_soc_when_the_field_is_depleted() -> None:
    """An empty action field at select-strategy costs 0.14 of HL SoC (COMPAS), on top of
    eq. 7's step; without the penalty HL SoC stays on the grid of tenths."""
    lv = load_level("c")  # monitoring empties the field: regenerate
    p = ModelParams.full(k=0.5, threshold=0.7).without_noise()
    for penalty in (0.14, 0.0):
        r = simulate(lv, p.replace(depletion_penalty=penalty), [1], record_internals=True)
        hl = r.traces["hl_soc"][:, 0]
        regen = _selection_rows(r.events[0], "regenerate")
        assert regen, "the field must be depleted at least once"
        for row in regen:
            d = row - 9  # the depleted select-strategy: 3 cycles before the goal
            drop = hl[d - 1] - hl[d]
            if penalty:
                assert drop == pytest.approx(0.14, abs=0.1 + 1e-9) and drop >= 0.04 - 1e-9
                assert round(hl[d] * 100) % 10 != 0 or hl[d] == 0.0
            else:
                assert abs(drop) <= 0.1 + 1e-9
        on_grid = np.abs(hl * 10 - np.round(hl * 10)) < 1e-9
        assert on_grid.all() != bool(penalty)


def test_escalation_gives_a_bias_to_an_unmarked_drift_in_level_d() -> None:
    """Under the unmarked drift of level d a failing strategy is explained by a hidden
    disturbance (none -> weak -> medium ...), which reaches the SCL as a compensation
    bias; without the explanation an unmarked drift never gets one. With the medium bias
    the ship holds its goal closer than the (1 - K) T d = 10.5 px a K = 0.3 agent leaves
    of a 60 px/s drift uncompensated (measured: median 7.5 px over the 186 ticks with the
    medium bias; the held keys let it wander within their band, item 13 of
    model/NOTES.md, so it is not within the 5 px of the press tolerance)."""
    lv = load_level("d")
    p = ModelParams.full(k=0.3, threshold=0.5).without_noise()
    on = simulate(lv, p, [1], record_internals=True, record_frames=True)
    off = simulate(lv, p.replace(escalate_disturbance=False), [1], record_internals=True)
    n = int(on.ticks[0])
    in_zone = on.frames["drift"][:n, 0] != 0
    bias = on.traces["bias"][:n, 0]
    assumed = [e["disturbance"] for e in on.events[0] if e["kind"] == "disturbance_assumed"]
    assert assumed[:2] == ["weak", "medium"]
    assert np.count_nonzero(bias[in_zone] == 2) > 60  # medium, the drift's own class
    chosen = [e["bias"] for e in on.events[0] if e["kind"] == "strategy_selected"]
    assert chosen[0] == "none" and "medium" in chosen
    assert not np.any(off.traces["bias"][: int(off.ticks[0]), 0])
    assert not any(e["kind"] == "disturbance_assumed" for e in off.events[0])
    # the bias reaches the SCL's strategy: with the medium bias the strategy's movement
    # compensates the drift (K = 0.3 follows the strategy), so the ship holds its goal
    # closer than an uncompensated (1 - K) T d
    x, g = on.frames["x"][:n, 0], on.traces["movement_goal_x"][:n, 0]
    held = in_zone & (bias == 2)
    uncompensated = (1 - p.k) * p.approach_s * 60.0
    assert np.median(np.abs(x - g)[held]) < uncompensated


def test_a_marker_replaces_the_explained_disturbance() -> None:
    """Where a colour announces the disturbance the CCL does not explain it away: on a
    marked zone monitoring selects the next strategy, with the colour's class. (After the
    zone, where no colour is seen, a low SoC may again be explained by a hidden drift:
    measured in seed 1, a monitor selection with the weak class after the situation
    change that ends the zone.)"""
    lv = parse_level(stochastic_level())
    r = simulate(lv, ModelParams.full(k=0.5, threshold=0.7), list(range(3)), record_internals=True)
    for ev in r.events:
        sel = [e for e in ev if e["kind"] == "strategy_selected"]
        marked = min(e["tick"] for e in sel if e["bias"] == "stochastic")  # purple encoded
        # the colour holds until the situation change that drops its class
        end = min(
            (
                e["tick"]
                for e in sel
                if e["tick"] > marked and e["reason"] == "situation" and e["bias"] != "stochastic"
            ),
            default=np.inf,
        )
        after = [e for e in sel if marked < e["tick"] < end and e["reason"] == "monitor"]
        assert len(after) >= 2
        assert all(e["bias"] == "stochastic" for e in after)
        assumed = [e for e in ev if e["kind"] == "disturbance_assumed" and marked < e["tick"] < end]
        assert not assumed


@pytest.mark.slow
def test_threshold_changes_path_selections_and_changes_noise_free() -> None:
    """Noise-free, K = 0.5: thresholds 0.3 and 0.7 give different paths and selections in
    three paper levels (c, d, e; in a, b and f HL SoC stays above 0.7 and the threshold
    cannot act), and different strategy-change counts at the measure's default 10 ms
    steps (the authors') in two (c, d). Measured: max |x(0.3) - x(0.7)| 0 / 0 / 34 / 117 / 113 / 0 px in a-f;
    selections 15/27 in c, 4/14 in d, 4/13 in e (3/3 in f); strategy changes at 10 ms
    steps 8/6 in c, 0/2 in d, 0/0 in e, 2/2 in f. At 50 ms steps no level has a change:
    no submovement (at most 0.25 s) is kept for 6 x 50 ms. "In at least three levels"
    does not hold for the counts at either step (model/NOTES.md, "The strategy-change
    measure"); with one press per movement (max_press_s None) it held at 10 ms (c, d, e)."""
    from soclab.analysis.measures import ACTR_STEP_S, count_strategy_changes
    from soclab.levels.registry import paper_levels

    path_differs, selections_differ, changes_differ, changes50_differ = [], [], [], []
    for lv in paper_levels():
        ps = [ModelParams.full(k=0.5, threshold=t).without_noise() for t in (0.3, 0.7)]
        r = simulate(lv, ps, [1, 1], record_frames=True, record_internals=True)
        n = int(r.ticks.min())
        if np.abs(r.frames["x"][:n, 0] - r.frames["x"][:n, 1]).max() > 1.0:
            path_differs.append(lv.id)
        if r.strategy_selections[0] != r.strategy_selections[1]:
            selections_differ.append(lv.id)
        c = count_strategy_changes(r.traces["input"].T, lengths=r.ticks)
        if c[0] != c[1]:
            changes_differ.append(lv.id)
        c50 = count_strategy_changes(r.traces["input"].T, lengths=r.ticks, step_s=ACTR_STEP_S)
        if c50[0] != c50[1]:
            changes50_differ.append(lv.id)
    assert len(path_differs) >= 3, path_differs
    assert len(selections_differ) >= 3, selections_differ
    assert len(changes_differ) >= 2, changes_differ
    assert changes50_differ == [], changes50_differ
