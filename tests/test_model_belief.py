"""Eq. 1–4 of Kahl et al. (2021) against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from soclab.model import belief


def test_free_energy_uniform_equals_log_n() -> None:
    u = np.full(4, 0.25)
    # H(uniform) = ln 4 and KL(u‖u) = 0.
    assert belief.free_energy(u, u) == pytest.approx(math.log(4))


def test_identical_distributions_have_zero_kl() -> None:
    p = np.array([0.1, 0.2, 0.3, 0.4])
    assert belief.kl_divergence(p, p) == pytest.approx(0.0, abs=1e-15)
    assert belief.free_energy(p, p) == pytest.approx(belief.entropy(p))


def test_free_energy_peaked_prediction_against_uniform_evidence() -> None:
    top = np.array([1.0, 0.0, 0.0, 0.0])
    bottom = np.full(4, 0.25)
    # H(top) = 0; KL = 1 * ln(1 / 0.25) = ln 4.
    assert belief.free_energy(top, bottom) == pytest.approx(math.log(4))


def test_free_energy_two_hypotheses_by_hand() -> None:
    top, bottom = np.array([0.5, 0.5]), np.array([0.9, 0.1])
    h = math.log(2)
    kl = 0.5 * math.log(0.5 / 0.9) + 0.5 * math.log(0.5 / 0.1)
    assert belief.free_energy(top, bottom) == pytest.approx(h + kl)
    assert h + kl == pytest.approx(1.20397, abs=1e-5)


def test_precision_by_hand_and_floor() -> None:
    top, bottom = np.array([0.5, 0.5]), np.array([0.9, 0.1])
    # error [0.4, -0.4]: variance 0.16, π = ln(1/0.16).
    assert belief.precision(top, bottom) == pytest.approx(math.log(6.25))
    u = np.full(4, 0.25)
    # zero error: the variance is floored at 1e-5.
    assert belief.precision(u, u) == pytest.approx(math.log(1e5))


def test_pooled_precision_over_history() -> None:
    hist = np.array([[0.4, -0.4], [0.0, 0.0]])
    # pooled over 4 values: mean 0, var = (0.16+0.16)/4 = 0.08.
    assert belief.pooled_precision(hist) == pytest.approx(math.log(1 / 0.08))


def test_kalman_gain_by_hand_and_range() -> None:
    F = 1.20397
    pi = math.log(6.25)
    assert belief.kalman_gain(F, pi) == pytest.approx(F / (F + pi))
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
    assert post.sum() == pytest.approx(1.0)
    # K = 0 keeps the prediction, K = 1 takes the evidence (up to smoothing).
    np.testing.assert_allclose(belief.update(top, bottom, 0.0), top, atol=1e-3)
    np.testing.assert_allclose(belief.update(top, bottom, 1.0), bottom, atol=1e-3)
    # K outside [0, 1] is clipped rather than producing negative probabilities.
    assert np.all(belief.update(top, bottom, 3.0) > 0)


def test_batched_rows_equal_single_calls() -> None:
    rng = np.random.default_rng(1)
    top = belief.normalise(rng.random((5, 61)))
    bottom = belief.normalise(rng.random((5, 61)))
    K = rng.random(5)
    F = belief.free_energy(top, bottom)
    pi = belief.precision(top, bottom)
    post = belief.update(top, bottom, K)
    assert F.shape == pi.shape == (5,)
    assert post.shape == (5, 61)
    np.testing.assert_allclose(post.sum(axis=-1), 1.0)
    for i in range(5):
        assert F[i] == belief.free_energy(top[i], bottom[i])
        assert pi[i] == belief.precision(top[i], bottom[i])
        np.testing.assert_array_equal(post[i], belief.update(top[i], bottom[i], K[i]))
    assert np.all(belief.kalman_gain(F, pi) <= 1)


def test_map_index_first_on_ties() -> None:
    assert belief.map_index(np.array([0.2, 0.4, 0.4])) == 1
    np.testing.assert_array_equal(belief.map_index(np.eye(3)), [0, 1, 2])
