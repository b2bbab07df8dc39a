"""Precision-weighted belief update of a layer (Kahl et al. 2021, §3.1.3, eq. 1–4).

Each layer holds a discrete distribution over its hypotheses. A top-down prediction
P⁺ (from the layer above, combined with the layer's own last posterior) and a
bottom-up evidence distribution P⁻ (from the layer below) are blended by a Kalman
gain K that the layer computes from its free energy F and its precision π.

Every function accepts batches: the **last axis holds the hypotheses**, any leading
axes are independent layers (e.g. one per agent). Reductions run only along the last
axis, so one agent's numbers never depend on the other rows of a batch.

Numerical guards (design §4.1): the prediction-error variance is floored at
``VAR_FLOOR`` (a guard against ln 0 only, far below any variance the smoothed
distributions produce), K is clipped to [0, 1], and a posterior gets ``SMOOTHING``
added to every entry and is renormalised, so that no hypothesis ever reaches
probability 0 (which would make the next KL divergence infinite and freeze the belief).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Floor of the prediction-error variance in eq. 3, so π stays finite (≤ ln 1e12 ≈ 27.6).
#: Only a guard: a smoothed posterior (``SMOOTHING``) differs from the evidence it took
#: in full by a variance of ≈ 3e-8 over 61 hypotheses, so the floor never decides π.
VAR_FLOOR = 1e-12
#: Added to every posterior entry before renormalising (eq. 1 guard, COMPAS value).
SMOOTHING = 1e-4
#: Entries below this are treated as 0 inside logarithms (0 · log 0 = 0).
_TINY = 1e-300
# 0-d arrays of the constants: numpy converts a Python float anew in every call (which
# costs as much as the operation itself on one agent's 61 hypotheses); same float64 values
_0, _1, _SMOOTHING = np.array(0.0), np.array(1.0), np.array(SMOOTHING)


def _as_float(a: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(a, dtype=np.float64)


def free_energy(
    p_top: ArrayLike, p_bottom: ArrayLike, log_p_bottom: ArrayLike | None = None
) -> NDArray[np.float64] | float:
    """Free energy of a layer, eq. 4: F = H(P⁺) + D_KL(P⁺ ‖ P⁻).

    H(P⁺) is how uncertain the prediction is, the KL term how far the evidence
    departs from it. Their sum is the cross-entropy −Σ P⁺ ln P⁻, which is how it is
    computed (one logarithm instead of two; a test checks it against H + KL).
    ``log_p_bottom`` may pass ln P⁻ if the caller already has it. Natural logs.
    Returns a float for single distributions and an array for batches.
    """
    p_top = _as_float(p_top)
    if log_p_bottom is None:
        log_p_bottom = np.log(np.maximum(_as_float(p_bottom), _TINY))
    f = -(p_top * log_p_bottom).sum(axis=-1)
    return float(f) if np.ndim(f) == 0 else f


def precision(var: ArrayLike) -> NDArray[np.float64] | float:
    """Precision of a layer, eq. 3: π = ln(1 / σ²(P⁻ − P⁺)), σ² floored at ``VAR_FLOOR``.

    ``var`` is the variance of the prediction error P⁻ − P⁺: across the hypotheses of
    one error vector (:func:`error_variance`) or over the entries of the error vectors
    pooled over a short history (:class:`ErrorPool`, as the SCL and COMPAS do).
    """
    v = np.maximum(_as_float(var), VAR_FLOOR)
    if np.ndim(v) == 0:
        return -math.log(float(v))
    # the C library's log, element by element, as the compiled kernel's (model.scl_kernels):
    # numpy's vectorised log differs from it in the last bit for some inputs, and a run
    # must not depend on which path or batch computed it
    return np.negative(np.fromiter(map(math.log, v.ravel().tolist()), float, v.size)).reshape(
        v.shape
    )


def error_variance(p_top: ArrayLike, p_bottom: ArrayLike) -> NDArray[np.float64] | float:
    """σ²(P⁻ − P⁺) across the hypotheses (last axis) of one prediction-error vector."""
    d = _as_float(p_bottom) - _as_float(p_top)
    v = d.var(axis=-1)
    return float(v) if np.ndim(v) == 0 else v


class ErrorPool:
    """The variance of the prediction errors P⁻ − P⁺ of N layers over their last ``history`` ticks.

    COMPAS pools the last 30 error vectors (``deque(maxlen=30)``) and takes ``np.var``
    over all their entries. Both distributions sum to 1, so every error vector has
    mean 0 and the pooled variance is the mean of the squared entries; a ring of
    per-tick sums of squares and their running total keep it O(1) per tick. Rows are
    independent (no reduction across layers).
    """

    def __init__(self, n: int, history: int) -> None:
        self.history = history
        self.sq = np.zeros((n, history))
        self.total = np.zeros(n)
        self.count = 0
        self._scale = 1.0

    def push(self, p_top: np.ndarray, p_bottom: np.ndarray, t: int) -> None:
        """Add tick t's error vectors (N, H); the oldest one leaves once ``history`` are held."""
        d = p_bottom - p_top
        d *= d
        sq = np.add.reduce(d, axis=1)  # (= d.sum(axis=1), without the method's wrapper)
        slot = t % self.history
        self.total += sq - self.sq[:, slot]
        self.sq[:, slot] = sq
        if self.count < self.history:
            self.count += 1
            self._scale = 1.0 / (self.count * p_top.shape[1])

    def variance(self) -> np.ndarray:
        """σ² over every entry of the pooled error vectors, per layer (N,)."""
        return self.total * self._scale


def kalman_gain(F: ArrayLike, pi: ArrayLike) -> NDArray[np.float64] | float:
    """Kalman gain of a layer, eq. 2: K = F / (F + π), clipped to [0, 1].

    High free energy (a surprised or uncertain layer) pushes K towards 1, so the
    evidence dominates; high precision (errors that have been consistently small)
    pushes it towards 0, so the prediction is kept. If F + π is 0 the gain is 0.5.
    """
    F, pi = _as_float(F), _as_float(pi)
    den = F + pi
    safe = np.where(den == 0, 1.0, den)
    k = np.where(den == 0, 0.5, F / safe)
    k = np.clip(k, 0.0, 1.0)
    return float(k) if np.ndim(k) == 0 else k


def update(p_top: ArrayLike, p_bottom: ArrayLike, K: ArrayLike) -> NDArray[np.float64]:
    """Posterior of a layer, eq. 1: P = P⁺ + K (P⁻ − P⁺), smoothed and renormalised.

    ``K`` is a scalar or one gain per distribution (shape of the leading axes).
    After the linear update, ``SMOOTHING`` is added to every entry and each
    distribution is renormalised (design §4.1).
    """
    p_top, p_bottom = _as_float(p_top), _as_float(p_bottom)
    k = np.minimum(np.maximum(_as_float(K), _0), _1)
    if k.ndim:
        k = k[..., None]
    post = p_bottom - p_top
    post *= k
    post += p_top
    post += _SMOOTHING
    post /= np.add.reduce(post, axis=-1, keepdims=True)  # (= post.sum, without its wrapper)
    return post
