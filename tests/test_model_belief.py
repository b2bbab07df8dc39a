"""Eq. 1–4 of Kahl et al. (2021) against direct transcriptions and values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from soclab.model import belief


def random_dists(n: int, h: int = 61, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a, b = rng.random((n, h)) + 1e-3, rng.random((n, h)) + 1e-3
    return a / a.sum(1, keepdims=True), b / b.sum(1, keepdims=True)


# -------------------------------------------------- direct transcriptions
def test_eq4_free_energy_is_entropy_plus_kl() -> None:
    """F = H(P+) + D_KL(P+ || P-), written out term by term."""
    top, bottom = random_dists(6)
    for i in range(6):
        H = -sum(p * math.log(p) for p in top[i])
        KL = sum(p * math.log(p / q) for p, q in zip(top[i], bottom[i], strict=True))
        assert belief.free_energy(top[i], bottom[i]) == pytest.approx(H + KL, rel=1e-12)
    np.testing.assert_allclose(
        belief.free_energy(top, bottom),
        [belief.free_energy(t, b) for t, b in zip(top, bottom, strict=True)],
    )


def test_eq3_precision_is_log_inverse_error_variance() -> None:
    """pi = ln(1 / sigma^2(P- - P+)), the variance across the hypotheses."""
    top, bottom = random_dists(4, seed=1)
    for i in range(4):
        e = bottom[i] - top[i]
        mean = sum(e) / len(e)
        var = sum((v - mean) ** 2 for v in e) / len(e)
        assert belief.error_variance(top[i], bottom[i]) == pytest.approx(var, rel=1e-12)
        assert belief.precision(var) == pytest.approx(math.log(1 / var), rel=1e-12)


def test_eq3_pooled_as_compas_pools_it() -> None:
    """The SCL's pool: np.var over every entry of the last 30 error vectors (COMPAS
    ``deque(maxlen=30)``), written out here, against the running sum of ErrorPool."""
    rng = np.random.default_rng(7)
    pool, kept = belief.ErrorPool(3, 30), []
    for t in range(75):
        top, bottom = random_dists(3, seed=100 + t)
        pool.push(top, bottom, t)
        kept = [*kept[-29:], bottom - top]
        if t in (0, 1, 29, 30, 74) or rng.random() < 0.1:
            for i in range(3):
                entries = [v for e in kept for v in e[i]]
                mean = sum(entries) / len(entries)
                var = sum((v - mean) ** 2 for v in entries) / len(entries)
                assert pool.variance()[i] == pytest.approx(var, rel=1e-9)


def test_eq2_kalman_gain_is_f_over_f_plus_pi() -> None:
    rng = np.random.default_rng(2)
    F, pi = rng.random(20) * 5, rng.random(20) * 10
    np.testing.assert_allclose(belief.kalman_gain(F, pi), F / (F + pi), rtol=1e-15)


def test_eq1_posterior_is_prediction_plus_gain_times_error() -> None:
    """P = P+ + K (P- - P+), then the design's smoothing (+1e-4, renormalised)."""
    top, bottom = random_dists(5, seed=3)
    K = np.array([0.0, 0.3, 0.5, 0.7, 1.0])
    post = belief.update(top, bottom, K)
    for i in range(5):
        raw = [t + K[i] * (b - t) for t, b in zip(top[i], bottom[i], strict=True)]
        smoothed = [v + belief.SMOOTHING for v in raw]
        np.testing.assert_allclose(post[i], np.array(smoothed) / sum(smoothed), rtol=1e-12)


# -------------------------------------------------------- values by hand
def test_free_energy_uniform_equals_log_n() -> None:
    u = np.full(4, 0.25)
    # H(uniform) = ln 4 and KL(u‖u) = 0.
    assert belief.free_energy(u, u) == pytest.approx(math.log(4))


def test_free_energy_peaked_prediction_against_uniform_evidence() -> None:
    top = np.array([1.0, 0.0, 0.0, 0.0])
    bottom = np.full(4, 0.25)
    # H(top) = 0; KL = 1 * ln(1 / 0.25) = ln 4; entries with P+ = 0 count 0.
    assert belief.free_energy(top, bottom) == pytest.approx(math.log(4))


def test_free_energy_two_hypotheses_by_hand() -> None:
    top, bottom = np.array([0.5, 0.5]), np.array([0.9, 0.1])
    assert belief.free_energy(top, bottom) == pytest.approx(1.20397, abs=1e-5)
    # ln P- may be passed in (the SCL looks it up); the result is the same
    assert belief.free_energy(top, bottom, np.log(bottom)) == belief.free_energy(top, bottom)


def test_precision_by_hand_and_floor() -> None:
    top, bottom = np.array([0.5, 0.5]), np.array([0.9, 0.1])
    # error [0.4, -0.4]: variance 0.16, π = ln(1/0.16).
    assert belief.precision(belief.error_variance(top, bottom)) == pytest.approx(math.log(6.25))
    u = np.full(4, 0.25)
    # zero error: the variance is floored (a guard only, far below the smoothing's 1e-6)
    assert belief.precision(belief.error_variance(u, u)) == pytest.approx(math.log(1e12))
    # a posterior that has taken the evidence fully (K = 1) still differs from it by the
    # smoothing, by far more than the floor: the floor never decides an SCL's pi
    g = np.exp(-0.5 * ((np.arange(61) - 30) / 4.0) ** 2)
    g /= g.sum()
    post = belief.update(g, g, 1.0)
    assert belief.error_variance(post, g) > 1e4 * belief.VAR_FLOOR


def test_kalman_gain_by_hand_and_range() -> None:
    F = 1.20397
    pi = math.log(6.25)
    assert belief.kalman_gain(F, pi) == pytest.approx(0.39648, abs=1e-4)
    # Guards: negative π (var > 1) or both 0 keep K in [0, 1].
    assert belief.kalman_gain(1.0, -0.5) == 1.0
    assert belief.kalman_gain(0.0, 0.0) == 0.5
    ks = belief.kalman_gain(np.linspace(0, 5, 11), np.linspace(-2, 12, 11))
    assert np.all((ks >= 0) & (ks <= 1))


def test_update_by_hand_sums_to_one() -> None:
    top, bottom = np.array([0.5, 0.5]), np.array([0.9, 0.1])
    post = belief.update(top, bottom, 0.5)
    expect = (np.array([0.7, 0.3]) + 1e-4) / (1 + 2e-4)
    np.testing.assert_allclose(post, expect, rtol=1e-12)
    # K = 0 keeps the prediction, K = 1 takes the evidence (up to smoothing).
    np.testing.assert_allclose(belief.update(top, bottom, 0.0), top, atol=1e-3)
    np.testing.assert_allclose(belief.update(top, bottom, 1.0), bottom, atol=1e-3)
    # K outside [0, 1] is clipped rather than producing negative probabilities.
    assert np.all(belief.update(top, bottom, 3.0) > 0)
    # the inputs are not modified
    assert top.tolist() == [0.5, 0.5] and bottom.tolist() == [0.9, 0.1]


def test_batched_rows_equal_single_calls() -> None:
    top, bottom = random_dists(5, seed=4)
    K = np.random.default_rng(1).random(5)
    F = belief.free_energy(top, bottom)
    pi = belief.precision(belief.error_variance(top, bottom))
    post = belief.update(top, bottom, K)
    assert F.shape == pi.shape == (5,) and post.shape == (5, 61)
    for i in range(5):
        assert F[i] == pytest.approx(belief.free_energy(top[i], bottom[i]), rel=1e-15)
        assert pi[i] == belief.precision(belief.error_variance(top[i], bottom[i]))
        np.testing.assert_array_equal(post[i], belief.update(top[i], bottom[i], K[i]))
