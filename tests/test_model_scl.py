"""SCL: eq. 5–6 against the paper, K mixing strategy and reaction (eq. 1), compensation
that lands on the goal, LL SoC measuring whether the goal is reached, and what K does to
the path on the paper levels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from soclab.levels.engine import Engine
from soclab.levels.format import parse_level
from soclab.levels.registry import load_level, paper_levels
from soclab.model import belief
from soclab.model.agent import SoCAgent
from soclab.model.movement import (
    compensation_bias,
    intended_velocity,
    ll_soc_likelihood,
    ll_soc_update,
)
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate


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


# ------------------------------------------------------------ eq. 5 and 6
def test_eq6_against_the_paper_with_peak_one() -> None:
    """p(x) = 1/sqrt(2 pi sigma) exp(-(x - mu)^2 / (2 sigma^2)), without the normaliser."""
    rng = np.random.default_rng(0)
    m, mu = rng.normal(0, 5, 50), rng.normal(0, 5, 50)
    for sigma in (0.5, 1.0, 2.45):
        printed = 1 / math.sqrt(2 * math.pi * sigma) * np.exp(-((m - mu) ** 2) / (2 * sigma**2))
        np.testing.assert_allclose(
            ll_soc_likelihood(m, mu, sigma), printed * math.sqrt(2 * math.pi * sigma), rtol=1e-12
        )
    assert ll_soc_likelihood(np.array([3.0]), np.array([3.0]), 2.0)[0] == 1.0


def test_eq5_against_the_paper() -> None:
    """s_t = s_{t-1} + K_t (p(m') - s_{t-1}), step by step for a sequence."""
    rng = np.random.default_rng(1)
    p, K = rng.random(40), rng.random(40)
    s_ref, s = 0.7, np.array([0.7])
    for t in range(40):
        s_ref = s_ref + K[t] * (p[t] - s_ref)
        s = ll_soc_update(s, np.array([K[t]]), np.array([p[t]]))
        assert s[0] == pytest.approx(s_ref, abs=1e-15)
        assert 0.0 <= s[0] <= 1.0


# ------------------------------------------- K mixes strategy and reaction
def run(level, params, seeds=(0,)):
    return simulate(level, params, list(seeds), record_internals=True, record_frames=True)


def test_the_hot_path_is_eq1_to_eq4_of_model_belief() -> None:
    """What the SCL logs (F, pi, K, the posterior) is eq. 1-4 of the top-down strategy and
    the bottom-up reaction it logs; the command is the MAP of that posterior."""
    lv = drift_level(strength=60, marker="orange")
    for params in (ModelParams.baseline(), ModelParams.full(k=0.3, threshold=0.5)):
        eng = Engine(lv, 3)
        obs = eng.reset([1, 2, 3])
        agent = SoCAgent(lv, params, [1, 2, 3])
        agent.reset(obs)
        for t in range(700):
            agent.act(obs)
            s = agent.scl
            if t in (60, 400, 480, 699):
                pt, pb = s.p_top, s.p_bottom
                H = -(pt * np.log(pt)).sum(1)
                F = H + (pt * np.log(pt / pb)).sum(1)  # eq. 4 written out
                np.testing.assert_allclose(s.free_energy, F, rtol=1e-9)
                np.testing.assert_allclose(
                    s.precision, np.log(1 / s._sq_total * s.n_err * s.n_hyp), rtol=1e-12
                )
                if params.dynamic_k:
                    np.testing.assert_allclose(
                        s.k, belief.kalman_gain(s.free_energy, s.precision), rtol=1e-12
                    )
                else:
                    assert np.all(s.k == params.k)
                np.testing.assert_array_equal(s.post, belief.update(s.p_top, s.p_bottom, s.k))
                np.testing.assert_array_equal(s.v_command, s.hyp[s.post.argmax(1)] * s.bin_speed)
            eng.step(agent.scl.action)
            obs = eng.observe()


def test_fixed_k_leans_to_strategy_at_0_3_and_to_reaction_at_0_7() -> None:
    """Unmarked drift: the strategy (the CCL's goal, no bias for a hidden drift) and the
    reaction (the goal plus compensation of the felt drift) disagree; the command follows
    the strategy at K = 0.3 and the reaction at K = 0.7."""
    lv = drift_level(strength=60)
    for k, follows in ((0.3, "v_strategy"), (0.7, "v_reaction")):
        r = run(lv, ModelParams.full(k=k, threshold=0.0).without_noise())
        y = r.frames["y"][:, 0]
        zone = (y > 1300) & (y < 2600)
        tr = r.traces
        other = "v_reaction" if follows == "v_strategy" else "v_strategy"
        gap = np.abs(tr["v_strategy"][zone, 0] - tr["v_reaction"][zone, 0])
        assert gap.min() > 40, "strategy and reaction must disagree here"
        near = np.abs(tr["v_command"][zone, 0] - tr[follows][zone, 0])
        far = np.abs(tr["v_command"][zone, 0] - tr[other][zone, 0])
        assert np.mean(near) < 8 and np.mean(far) > 40, (k, np.mean(near), np.mean(far))


def test_command_distance_from_the_strategy_grows_with_k() -> None:
    """Where strategy and reaction disagree, the larger K, the further the commanded
    movement is from the strategy's and the nearer to the reaction's (eq. 1 + MAP)."""
    lv = drift_level(strength=30)  # weak unmarked drift: the two overlap, so the mix is graded
    d_strat, d_react = [], []
    for k in (0.1, 0.3, 0.5, 0.7, 0.9):
        r = run(lv, ModelParams.full(k=k, threshold=0.0).without_noise())
        y = r.frames["y"][:, 0]
        zone = (y > 1300) & (y < 2600)
        tr = r.traces
        d_strat.append(np.mean(np.abs(tr["v_command"][zone, 0] - tr["v_strategy"][zone, 0])))
        d_react.append(np.mean(np.abs(tr["v_command"][zone, 0] - tr["v_reaction"][zone, 0])))
    assert np.all(np.diff(d_strat) > 0), d_strat
    assert np.all(np.diff(d_react) < 0), d_react


def test_path_distance_from_the_strategy_grows_with_k() -> None:
    """Where strategy and reaction disagree (a hidden weak drift: the strategy does not
    compensate it), the path's mean distance from the path of the strategy alone
    (K = 0) grows with K, and its distance from the movement goal shrinks: both serve
    the same goal (§3.2) and differ in what they compensate (measured 0.0, 0.5, 3.7,
    6.5, 7.0 px from the strategy's path; 7.2 to 0.5 px from the goal)."""
    lv = drift_level(strength=30)
    alone = run(lv, ModelParams.full(k=0.0, threshold=0.0).without_noise())
    y = alone.frames["y"][:, 0]
    zone = (y > 1000) & (y < 2600)
    x_strategy = alone.frames["x"][zone, 0]
    from_strategy, from_goal = [], []
    for k in (0.1, 0.3, 0.5, 0.7, 0.9):
        r = run(lv, ModelParams.full(k=k, threshold=0.0).without_noise())
        x = r.frames["x"][zone, 0]
        from_strategy.append(np.mean(np.abs(x - x_strategy)))
        from_goal.append(np.mean(np.abs(x - r.traces["movement_goal_x"][zone, 0])))
    assert np.all(np.diff(from_strategy) > 0), from_strategy
    assert np.all(np.diff(from_goal) < 0), from_goal
    assert from_strategy[-1] > 5.0 and from_goal[-1] < 1.0


def test_strategy_compensation_bias_takes_the_felt_direction() -> None:
    """A colour gives a strength; the direction comes from the felt push, once it is at
    least half the announced strength (NOTES.md)."""
    speeds = np.array([0.0, 30.0, 60.0, 120.0, 0.0])
    bias = np.array([1, 1, 1, 2, 3, 0, 4])
    felt = np.array([20.0, -20.0, 10.0, 40.0, -70.0, 50.0, 50.0])
    np.testing.assert_array_equal(
        compensation_bias(bias, felt, speeds), [-30.0, 30.0, 0.0, -60.0, 120.0, 0.0, 0.0]
    )


def test_marked_drift_strategy_compensates_before_the_reaction_has_caught_up() -> None:
    """On a marked zone a low K lets the CCL's bias compensate at once (the announced
    strength), a high K waits for the inferred drift: the paths differ at the onset."""
    lv = drift_level(strength=60, marker="orange")
    lo = run(lv, ModelParams.full(k=0.1, threshold=0.0).without_noise())
    hi = run(lv, ModelParams.full(k=0.9, threshold=0.0).without_noise())
    assert not np.array_equal(lo.frames["x"], hi.frames["x"])


# ------------------------------------------------- compensation lands on the goal
@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("strength", [30, 60, 120])
def test_compensation_lands_on_the_goal(direction: str, strength: float) -> None:
    """Noise-free, steady drift: the ship settles within 2 px of its goal (baseline; the
    full model with a reaction-leaning K; the full model leaning on a correct colour)."""
    colour = {30: "yellow", 60: "orange", 120: "red"}[strength]
    cases = (
        (ModelParams.baseline(), "none"),
        (ModelParams.full(k=0.7, threshold=0.5), "none"),
        (ModelParams.full(k=0.1, threshold=0.5), colour),
    )
    for params, marker in cases:
        r = run(drift_level(strength, direction, marker), params.without_noise())
        y, x = r.frames["y"][:, 0], r.frames["x"][:, 0]
        settled = (y > 1500) & (y < 2600)
        goal = r.traces["movement_goal_x"][settled, 0]
        assert np.abs(x[settled] - goal).max() <= 2.0 + 1e-9, (params, marker)
        assert r.crashes[0] == 0


def test_drift_estimate_converges_to_true_drift() -> None:
    """Noise-free the forward model's inferred force is the drift; with the default noise
    it also absorbs what motor jitter takes off the pressed keys (NOTES.md), so it is
    right in sign and within 15 % on average."""
    for direction, sign in (("right", 1), ("left", -1)):
        for params, tol_before, tol in (
            (ModelParams.baseline().without_noise(), 1e-9, 0.5),
            (ModelParams.baseline(), 4.0, 9.0),
        ):
            r = run(drift_level(strength=60, direction=direction), params)
            y = r.frames["y"][:, 0]
            est = r.traces["drift_estimate"][:, 0]
            assert abs(est[y < 880].mean()) <= tol_before
            assert abs(est[(y > 1500) & (y < 2600)].mean() - sign * 60) < tol


def test_intended_velocity_is_a_saturated_first_order_pull() -> None:
    v = intended_velocity(
        np.array([400.0, 400.0, 400.0]), np.array([390.0, 100.0, 700.0]), 0.25, 120
    )
    np.testing.assert_allclose(v, [40.0, 120.0, -120.0])


# ------------------------------------------------ LL SoC refers to the goal
def test_ll_soc_falls_when_the_ship_is_pushed_away_from_its_goal() -> None:
    """A drift faster than the steering (150 px/s) pushes the ship off its goal: LL SoC
    falls, HL SoC follows (eq. 7) and action monitoring changes the strategy."""
    lv = drift_level(strength=150)
    r = run(lv, ModelParams.full(k=0.5, threshold=0.5).without_noise())
    y = r.frames["y"][:, 0]
    ll, hl = r.traces["ll_soc"][:, 0], r.traces["hl_soc"][:, 0]
    assert ll[y < 880].min() > 0.99
    zone = (y > 1000) & (y < 2600)
    assert ll[zone].mean() < 0.2 and hl[zone].min() < 0.5
    monitor = [e for e in r.selections[0] if e["reason"] == "monitor"]
    assert monitor and min(e["tick"] for e in monitor) < np.argmax(y > 1300)


def test_ll_soc_stays_high_when_the_goal_is_reached_under_drift() -> None:
    r = run(drift_level(strength=60), ModelParams.full(k=0.7, threshold=0.5).without_noise())
    y = r.frames["y"][:, 0]
    assert r.traces["ll_soc"][(y > 1000) & (y < 2600), 0].min() > 0.9


def test_a_strategy_that_cannot_reach_its_goal_is_changed() -> None:
    """Level d (Fig. 1d): passing the left-lane obstacle on the right is upstream and too
    far against the hidden drift. LL SoC falls while the ship fails to reach that goal,
    and monitoring changes to the ship's own side, which passes."""
    lv = load_level("d")
    r = run(lv, ModelParams.full(k=0.7, threshold=0.5).without_noise())
    sel = r.selections[0]
    names = [e["strategy"] for e in sel]
    first = names.index("Oa")
    assert sel[first]["reason"] == "situation"
    assert names[first + 1] == "aO" and sel[first + 1]["reason"] == "monitor"
    ll = r.traces["ll_soc"][:, 0]
    assert ll[sel[first]["tick"] : sel[first + 1]["tick"]].min() < 0.2
    assert r.crashes[0] == 0


# ------------------------------------------------ K reaches behaviour
@pytest.mark.parametrize("level", [lv.id for lv in paper_levels()])
def test_path_differs_between_k_0_1_and_0_9(level: str) -> None:
    """Noise-free, every paper level (each has a marked drift or an obstacle)."""
    lv = load_level(level)
    lo = simulate(lv, ModelParams.full(k=0.1).without_noise(), [0], record_frames=True)
    hi = simulate(lv, ModelParams.full(k=0.9).without_noise(), [0], record_frames=True)
    n = min(lo.frames["x"].shape[0], hi.frames["x"].shape[0])
    assert not np.array_equal(lo.frames["x"][:n], hi.frames["x"][:n])
