"""SCL: LL SoC (eq. 5–6), the fast belief path against model.belief, drift inference."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.levels.engine import Engine
from soclab.levels.format import parse_level
from soclab.model import belief
from soclab.model.agent import SoCAgent, simulate
from soclab.model.params import ModelParams
from soclab.model.scl import ll_soc_likelihood, ll_soc_update


def drift_level(strength: float = 60, direction: str = "right", marker: str = "none", **extra):
    """A straight corridor with one uniform drift zone from y=900 to y=2700."""
    data = {
        "level": {"id": "t_drift", "length": 3600},
        "walls": {"left": [[250, 0], [250, 3600]], "right": [[550, 0], [550, 3600]]},
        "drift": [
            {
                "y0": 900,
                "y1": 2700,
                "kind": "uniform",
                "direction": direction,
                "strength": strength,
                "marker": marker,
            }
        ],
    }
    data.update(extra)
    return parse_level(data)


def test_ll_kernel_has_peak_one_and_falls_with_mismatch() -> None:
    m = np.array([0.0, 1.0, 3.0])
    p = ll_soc_likelihood(m, np.zeros(3), sigma=1.0)
    assert p[0] == 1.0
    assert p[0] > p[1] > p[2] > 0
    assert p[1] == pytest.approx(np.exp(-0.5))


def test_ll_update_moves_towards_likelihood_and_stays_in_unit_interval() -> None:
    s = np.array([0.2, 0.9])
    up = ll_soc_update(s, np.array([0.5, 0.5]), np.array([1.0, 1.0]))
    down = ll_soc_update(s, np.array([0.5, 0.5]), np.array([0.0, 0.0]))
    assert np.all(up > s) and np.all(down < s)
    assert np.all((up >= 0) & (up <= 1) & (down >= 0) & (down <= 1))


@pytest.mark.parametrize("params", [ModelParams.baseline(), ModelParams.full(k=0.3, threshold=0.5)])
def test_scl_belief_matches_equations(params: ModelParams) -> None:
    """The SCL's fused per-tick arithmetic equals eq. 1, 2 and 4 of model.belief."""
    lv = drift_level()
    eng = Engine(lv, 3)
    obs = eng.reset([1, 2, 3])
    agent = SoCAgent(lv, params, [1, 2, 3])
    agent.reset(obs)
    for t in range(400):
        u = agent.act(obs)
        eng.step(u)
        obs = eng.observe()
        if t in (50, 300, 330, 399):
            s = agent.scl
            np.testing.assert_allclose(
                s.free_energy, belief.free_energy(s.p_top, s.p_bottom), rtol=1e-10
            )
            np.testing.assert_allclose(s.post.sum(axis=1), 1.0, rtol=1e-12)
            if params.dynamic_k:
                np.testing.assert_allclose(
                    s.k, belief.kalman_gain(s.free_energy, s.precision), rtol=1e-12
                )
            else:
                assert np.all(s.k == params.k)
            np.testing.assert_allclose(
                s.post, belief.update(s.p_top, s.p_bottom, s.k), rtol=1e-9, atol=1e-15
            )
            assert np.all((s.k >= 0) & (s.k <= 1))


@pytest.mark.parametrize("direction,sign", [("right", 1), ("left", -1)])
@pytest.mark.parametrize("strength", [30, 60, 120])
def test_drift_estimate_converges_to_true_drift(direction: str, sign: int, strength: float) -> None:
    """Noise-free: exactly 0 before the zone, the right sign throughout once settled."""
    lv = drift_level(strength=strength, direction=direction)
    params = ModelParams.baseline().without_noise()
    r = simulate(lv, params, [0], record_internals=True, record_frames=True)
    y = r.frames["y"][:, 0]
    est = r.traces["drift_estimate"][:, 0]
    before = est[y < 880]
    settled = est[(y > 1500) & (y < 2600)]
    assert np.all(np.abs(before) < 1e-9)
    assert np.all(np.sign(settled) == sign)
    # within one bin (4 px/s) of the true drift once compensation has settled
    assert np.abs(settled.mean() - sign * strength) < 4.0


@pytest.mark.parametrize("direction,sign", [("right", 1), ("left", -1)])
@pytest.mark.parametrize("strength", [30, 60, 120])
def test_drift_estimate_converges_under_noise(direction: str, sign: int, strength: float) -> None:
    """With the default sensorimotor noise the estimate jitters but is right on average."""
    lv = drift_level(strength=strength, direction=direction)
    r = simulate(lv, ModelParams.baseline(), [0, 1, 2], record_internals=True, record_frames=True)
    for i in range(3):
        y = r.frames["y"][:, i]
        est = r.traces["drift_estimate"][:, i]
        assert np.abs(est[y < 880].mean()) < 4.0
        settled = est[(y > 1500) & (y < 2600)]
        assert np.mean(np.sign(settled) == sign) > 0.95
        assert np.abs(settled.mean() - sign * strength) < 4.0


def test_ll_soc_drops_on_unmarked_drift_and_recovers() -> None:
    """Noise-free (the mechanism). Under the default noise LL SoC sits near 0.5 and the
    drop at the drift onset is lost in the noise; see NOTES.md, "Effect of noise"."""
    lv = drift_level(strength=60)
    for params in (ModelParams.baseline(), ModelParams.full(k=0.5, threshold=0.5)):
        params = params.without_noise()
        r = simulate(lv, params, [0], record_internals=True, record_frames=True)
        y = r.frames["y"][:, 0]
        ll = r.traces["ll_soc"][:, 0]
        assert ll[y < 880].min() > 0.95
        entry = (y >= 900) & (y < 1200)
        assert ll[entry].min() < 0.5, "LL SoC must fall when the unexpected drift begins"
        assert ll[(y > 1500) & (y < 2600)].min() > 0.9, "and recover once compensated"


@pytest.mark.parametrize("noise", [False, True])
def test_compensation_keeps_the_ship_near_its_goal(noise: bool) -> None:
    """With compensation the steady offset from the goal is small despite the drift
    (120 px/s = full steering speed). The 50 ms motor delay adds a few px of lag."""
    lv = drift_level(strength=120)
    params = ModelParams.baseline() if noise else ModelParams.baseline().without_noise()
    r = simulate(lv, params, [0, 1], record_internals=True, record_frames=True)
    for i in range(2):
        y, x = r.frames["y"][:, i], r.frames["x"][:, i]
        settled = (y > 1600) & (y < 2600)
        assert np.abs(x[settled] - 400).max() < (30 if noise else 20)
        assert r.crashes[i] == 0
