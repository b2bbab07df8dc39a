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


def runs_over_k(level, ks, threshold: float = 0.0) -> list[dict[str, np.ndarray]]:
    """The noise-free full model at each K on seed 0, as one batch (a run does not depend
    on its batch, tests/test_model_agent.py): per K its frames and traces, to its end."""
    ps = [ModelParams.full(k=k, threshold=threshold).without_noise() for k in ks]
    r = run(level, ps, [0] * len(ks))
    return [
        {name: a[: r.ticks[i], i] for name, a in (r.traces | r.frames).items()}
        for i in range(len(ks))
    ]


def test_the_hot_path_is_eq1_to_eq4_of_model_belief() -> None:
    """What the SCL logs (F, pi, K, the posterior) is eq. 1-4 of the top-down strategy and
    the bottom-up reaction it logs; pi is eq. 3 transcribed (ln 1/var over the last 30
    error vectors, as COMPAS pools them); the command is the posterior mean movement."""
    lv = drift_level(strength=60, marker="orange")
    for params in (ModelParams.baseline(), ModelParams.full(k=0.3, threshold=0.5)):
        eng = Engine(lv, 3)
        obs = eng.reset([1, 2, 3])
        agent = SoCAgent(lv, params, [1, 2, 3])
        agent.reset(obs)
        errors = []
        for t in range(700):
            agent.act(obs)
            s = agent.scl
            errors = [*errors[-29:], s.p_bottom - s.p_top]
            if t in (5, 60, 400, 480, 699):
                pt, pb = s.p_top, s.p_bottom
                H = -(pt * np.log(pt)).sum(1)
                F = H + (pt * np.log(pt / pb)).sum(1)  # eq. 4 written out
                np.testing.assert_allclose(s.free_energy, F, rtol=1e-9)
                pooled = np.stack(errors, axis=1)  # (agents, ticks, hypotheses)
                var = pooled.reshape(len(pooled), -1).var(axis=1)
                np.testing.assert_allclose(s.precision, np.log(1 / var), rtol=1e-9)
                if params.dynamic_k:
                    np.testing.assert_allclose(
                        s.k, belief.kalman_gain(s.free_energy, s.precision), rtol=1e-12
                    )
                else:
                    assert np.all(s.k == params.k)
                np.testing.assert_array_equal(s.post, belief.update(s.p_top, s.p_bottom, s.k))
                mean = (s.post * s.hyp * s.bin_speed).sum(axis=1)
                np.testing.assert_allclose(s.v_command, mean, rtol=1e-12, atol=1e-12)
            eng.step(agent.scl.action)
            obs = eng.observe()


def test_the_command_weighs_strategy_and_reaction_by_k() -> None:
    """Unmarked drift: the strategy (the CCL's goal, no bias for a hidden drift) and the
    reaction (the goal plus compensation of the felt drift) disagree. The command is the
    posterior mean of eq. 1's mix, so it lies at (1 - K) strategy + K reaction (up to the
    smoothing of eq. 1) wherever both lie at least 2 sigma inside the +-120 px/s edge of
    the hypotheses, which truncates a Gaussian beyond it (measured there: mean error
    0.17 px/s at 30 px/s, 0.36-0.41 at 60; over all ticks at 60 px/s and K = 0.3 it is
    2.57): K = 0.5 weighs both equally, 0.3 leans to the strategy, 0.7 to the reaction
    (paper §4.1)."""
    p0 = ModelParams()
    edge = p0.n_half * 4.0 - 2 * p0.move_sigma * 4.0  # px/s (1 bin = 4 px/s)
    for strength in (30, 60):
        ks = (0.3, 0.5, 0.7)
        for k, tr in zip(ks, runs_over_k(drift_level(strength=strength), ks), strict=True):
            zone = (tr["y"] > 1300) & (tr["y"] < 2600)
            vs, vr, vc = (tr[name][zone] for name in ("v_strategy", "v_reaction", "v_command"))
            assert np.abs(vs - vr).min() >= 0.5 * strength, "strategy and reaction must disagree"
            inner = np.maximum(np.abs(vs), np.abs(vr)) <= edge
            assert inner.sum() > 0.1 * inner.size, (strength, k, inner.sum())
            err = np.abs(vc - ((1 - k) * vs + k * vr))[inner]
            assert np.mean(err) < 0.5, (strength, k)
            to_s, to_r = np.mean(np.abs(vc - vs)), np.mean(np.abs(vc - vr))
            if k == 0.5:
                assert abs(to_s - to_r) < 0.1 * (to_s + to_r), (to_s, to_r)
            else:
                assert (to_s < to_r) == (k < 0.5), (k, to_s, to_r)


def test_command_distance_from_the_strategy_grows_with_k() -> None:
    """Where strategy and reaction disagree, the larger K, the further the commanded
    movement is from the strategy's and the nearer to the reaction's (eq. 1 + MAP)."""
    lv = drift_level(strength=30)  # weak unmarked drift: the two overlap, so the mix is graded
    d_strat, d_react = [], []
    for tr in runs_over_k(lv, (0.1, 0.3, 0.5, 0.7, 0.9)):
        zone = (tr["y"] > 1300) & (tr["y"] < 2600)
        d_strat.append(np.mean(np.abs(tr["v_command"][zone] - tr["v_strategy"][zone])))
        d_react.append(np.mean(np.abs(tr["v_command"][zone] - tr["v_reaction"][zone])))
    assert np.all(np.diff(d_strat) > 0), d_strat
    assert np.all(np.diff(d_react) < 0), d_react


def test_offset_and_ll_soc_under_a_hidden_drift_follow_k() -> None:
    """A hidden drift d: the strategy does not compensate it, so the command compensates
    K d and the spring settles (1 - K) d T off the goal (T = approach_s): the ship's
    mean offset shrinks with K and lies within the press tolerance of (1 - K) d T. LL SoC
    (eq. 5-6) measures the part not compensated, so it grows with K, graded (measured
    0.39 / 0.51 / 0.71 / 0.88 / 0.98 at 30 px/s, 0.10 / 0.06 / 0.22 / 0.59 / 0.94 at 60)."""
    p0 = ModelParams()
    for strength in (30, 60):
        offsets, ll = [], []
        ks = (0.1, 0.3, 0.5, 0.7, 0.9)
        for k, r in zip(ks, runs_over_k(drift_level(strength=strength), ks), strict=True):
            zone = (r["y"] > 1500) & (r["y"] < 2600)
            offset = np.mean(r["x"][zone] - r["movement_goal_x"][zone])
            assert abs(offset - (1 - k) * strength * p0.approach_s) < p0.press_tolerance, (
                k,
                offset,
            )
            offsets.append(offset)
            ll.append(r["ll_soc"][zone].mean())
        assert np.all(np.diff(offsets) < 0), offsets
        if strength == 30:  # graded: K = 0.5 is neither lost nor full control
            assert np.all(np.diff(ll) > 0) and 0.2 < ll[2] < 0.9, ll
        else:  # (at 60 px/s K <= 0.3 leaves LL SoC near 0, where eq. 5's own K shows)
            assert np.all(np.diff(ll[1:]) > 0) and max(ll[:2]) < 0.15, ll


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
    """On a marked zone the CCL's bias compensates the announced strength as soon as the
    push is felt, while the reaction waits for the inferred drift: with the default noise
    (the drift filter settles in a few ticks) a low K's command is nearer the announced
    compensation at the onset and its ship is pushed less far (6 seeds, first 0.5 s of
    the zone; measured mean excursion 7.3 px at K = 0.1, 8.5 px at K = 0.9). Noise-free
    the drift is inferred within a tick, strategy and reaction agree and K = 0.1 and 0.9
    give the same path."""
    lv = drift_level(strength=60, marker="orange")
    seeds = list(range(6))
    ps = [ModelParams.full(k=k, threshold=0.0) for k in (0.1, 0.9)]
    r = simulate(
        lv, [p for p in ps for _ in seeds], seeds * 2, record_frames=True, record_internals=True
    )
    excursion, lead = [], []
    for i in range(len(ps) * len(seeds)):
        y = r.frames["y"][:, i]
        on = int(np.flatnonzero(y >= 900)[0])
        x = r.frames["x"][on : on + 30, i]
        excursion.append(float((x - x[0]).max()))
        v_s, v_r = r.traces["v_strategy"][on : on + 30, i], r.traces["v_reaction"][on : on + 30, i]
        v_c = r.traces["v_command"][on : on + 30, i]
        gap = np.abs(v_s - v_r) > 10  # ticks where the bias leads the inferred drift
        lead.append(float(np.mean(np.abs(v_c - v_s)[gap])) if gap.any() else np.nan)
    lo, hi = np.mean(excursion[: len(seeds)]), np.mean(excursion[len(seeds) :])
    assert lo < hi, (excursion,)
    assert np.nanmean(lead[: len(seeds)]) < np.nanmean(lead[len(seeds) :]), lead
    quiet = [run(lv, p.without_noise()) for p in ps]
    assert np.array_equal(quiet[0].frames["x"], quiet[1].frames["x"])


# ------------------------------------------------- compensation lands on the goal
@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("strength", [30, 60])
def test_compensation_lands_on_the_goal(direction: str, strength: float) -> None:
    """Noise-free, steady drift d: the ship settles on its goal within the motor's band,
    press tolerance + d * refractory period + one key-tick (13 px at 30 px/s, 19 px at
    60 px/s; measured at most 9.5 and 15): the baseline on its course, the full model with
    a reaction-leaning K (unmarked) and leaning on a correct colour."""
    colour = {30: "yellow", 60: "orange"}[strength]
    p0 = ModelParams()
    band = p0.press_tolerance + strength * p0.refractory_s + 2.0  # (a key-tick is 2 px)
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
        assert np.abs(x[settled] - goal).max() <= band, (params.variant, params.k, marker)
        assert r.crashes[0] == 0


@pytest.mark.parametrize("direction", ["left", "right"])
def test_a_drift_as_fast_as_the_steering_is_held(direction: str) -> None:
    """At 120 px/s the key can only cancel the drift, not win ground back: the ship stops
    (x within one key-tick over the settled zone), held off its goal by what it lost at
    the onset (measured 36-56 px), and does not crash. A submovement (max_press_s) does
    not end where the key-up would lose more than the next submovement wins, so the key
    stays down (without that rule the ship lost 6 px per key-up and crashed 1-4 times)."""
    for params, marker in (
        (ModelParams.baseline(), "none"),
        (ModelParams.full(k=0.7, threshold=0.5), "none"),
        (ModelParams.full(k=0.1, threshold=0.5), "red"),
    ):
        r = run(drift_level(120, direction, marker), params.without_noise())
        y, x = r.frames["y"][:, 0], r.frames["x"][:, 0]
        settled = (y > 1500) & (y < 2600)
        assert np.ptp(x[settled]) <= 2.0, (params.variant, params.k)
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
    """K = 0.9 compensates 90 % of a hidden 60 px/s drift: LL SoC stays above 0.9."""
    r = run(drift_level(strength=60), ModelParams.full(k=0.9, threshold=0.5).without_noise())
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
    assert ll[sel[first]["tick"] : sel[first + 1]["tick"] + 1].min() < 0.2


# ------------------------------------------------ K reaches behaviour
@pytest.mark.parametrize("level", [lv.id for lv in paper_levels()])
def test_path_differs_between_k_0_1_and_0_9(level: str) -> None:
    """K weighs the strategy's compensation against the reaction's (eq. 1, §4.1), so the
    path depends on K where the two differ: noise-free in the drift levels c-f (the
    colour says nothing of a hidden or stochastic drift). In a (the colour announces the
    drift's own strength) and b (no drift) they agree noise-free, and K does not change
    the path; in a the default noise makes the inferred drift differ from the announced
    one, and K acts. In b there is nothing to compensate but noise in the drift estimate,
    which stays within the press tolerance: K does not reach the keys there."""
    lv = load_level(level)

    def path(k, quiet):
        p = ModelParams.full(k=k)
        return simulate(lv, p.without_noise() if quiet else p, [0], record_frames=True)

    def differ(lo, hi):
        n = min(lo.frames["x"].shape[0], hi.frames["x"].shape[0])
        return not np.array_equal(lo.frames["x"][:n], hi.frames["x"][:n])

    quiet = differ(path(0.1, True), path(0.9, True))
    assert quiet == (level[0] not in "ab"), level
    if level[0] == "a":
        assert differ(path(0.1, False), path(0.9, False))
