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
from soclab.model.ccl import hl_soc_update, monitor_triggers
from soclab.model.memory import STRATEGY_CODES, load_memory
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
    hl = np.array([5, 5, 5, 0, 10])  # tenths
    ll = np.array([0.9, 0.45, 0.3, 0.0, 1.0])
    # LL > HL: +0.1; HL-0.1 <= LL <= HL: hold; LL < HL-0.1: -0.1; clipped to [0, 1]
    np.testing.assert_array_equal(hl_soc_update(hl, ll), [6, 5, 4, 0, 10])


def test_eq7_against_the_paper() -> None:
    """HL_t = HL_{t-1} + 1/10 if LL_t > HL_{t-1}; - 1/10 if LL_t < HL_{t-1} - 1/10; else
    unchanged, step by step for a long random LL sequence (clipped to [0, 1])."""
    rng = np.random.default_rng(7)
    ll = np.clip(np.cumsum(rng.normal(0, 0.15, 400)) * 0.2 + 0.5, 0, 1)
    hl_ref, tenths = 0.5, np.array([5])
    for v in ll:
        if v > hl_ref:
            hl_ref = min(hl_ref + 0.1, 1.0)
        elif v < hl_ref - 0.1:
            hl_ref = max(hl_ref - 0.1, 0.0)
        hl_ref = round(hl_ref, 12)  # HL SoC takes the values k/10 exactly
        tenths = hl_soc_update(tenths, np.array([v]))
        assert tenths[0] / 10 == pytest.approx(hl_ref, abs=1e-9)


def test_monitoring_needs_low_soc_and_the_300ms_window() -> None:
    fire = monitor_triggers(
        np.array([0.2, 0.2, 0.6]), np.array([0.5, 0.5, 0.5]), np.array([0.25, 0.3, 1.0]), 0.3
    )
    np.testing.assert_array_equal(fire, [False, True, False])


def test_hl_soc_moves_in_steps_of_a_tenth_every_50ms() -> None:
    lv = load_level("c")  # stochastic drift: HL SoC goes up and down
    r = simulate(lv, FULL, [3], record_internals=True)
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
        for j in range(1, len(ticks)):
            if reasons[j] == "monitor":
                n_monitor += 1
                # selected because HL SoC had fallen below the threshold when the
                # monitoring production fired, two cycles (6 ticks) before the goal
                # was set; the event's tick is the engine tick after that act()
                assert hl[ticks[j] - 1 - 6] < 0.7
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
