"""The SCL's equations and movement hypotheses (paper §3.2, §3.4.3, eq. 5–6).

Each equation is one small named function next to the table that serves it, and the
SCL module (:mod:`model.scl`) holds only the per-tick loop (docs/design.md §4.2). Here: the disturbance classes the CCL can announce, eq. 6
(:func:`ll_soc_likelihood`) and eq. 5 (:func:`ll_soc_update`), the spring's pull
toward the goal (:func:`intended_velocity`), the Gaussian over the movement
hypotheses (:func:`movement_distribution`) and its precomputed table
(:class:`MovementTable`), and the CCL strategy's compensation bias
(:func:`compensation_bias`). :class:`soclab.model.scl.SCL` calls each on the hot path.
"""

from __future__ import annotations

import numpy as np
from soclab.common import libm

#: Disturbance classes the CCL can announce (design §4.3), by marker code.
BIAS_NONE, BIAS_WEAK, BIAS_MEDIUM, BIAS_STRONG, BIAS_STOCHASTIC = 0, 1, 2, 3, 4
BIAS_NAMES = ("none", "weak", "medium", "strong", "stochastic")
#: The strategy's movement is this much wider under a stochastic marker: the CCL
#: expects a disturbance of unknown direction, so its prediction is less precise.
STOCHASTIC_WIDENING = 3.0
#: 0-d constants for the per-tick arithmetic (a Python float is converted in every call)
_ZERO, _HALF = np.array(0.0), np.array(0.5)


# --------------------------------------------------------------- equations
def ll_soc_likelihood(
    m_perceived: np.ndarray, m_intended: np.ndarray, sigma: float | np.ndarray
) -> np.ndarray:
    """Eq. 6 with peak 1: p(m′) = exp(−(m′ − μ)² / (2σ²)), μ = m_I the intended movement.

    The paper prints a normaliser 1/√(2πσ); with it p could exceed 1 (σ < 1/2π)
    and LL SoC would leave [0, 1], which eq. 7 compares against HL SoC in [0, 1].
    COMPAS's ``gaussian()`` drops it too, so p(m′) = 1 when the movement is as intended.
    """
    d = m_perceived - m_intended
    d *= d
    np.negative(d, out=d)
    d /= 2.0 * sigma * sigma
    return libm.exp(d, out=d)


def ll_soc_update(s_prev: np.ndarray, K: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Eq. 5: ŝ_t = ŝ_{t−1} + K_t (p(m′) − ŝ_{t−1}); stays in [0, 1] for K, p in [0, 1]."""
    return s_prev + K * (p - s_prev)


def intended_velocity(
    goal: np.ndarray, x: np.ndarray, approach_s: float, vmax: float
) -> np.ndarray:
    """The movement toward the goal (px/s): the spring's pull, (goal − x) / T, saturated.

    §3.2: the SCL is a damped spring whose equilibrium is the goal. With no inertia
    (§4) the spring is first order: it covers the remaining distance with time
    constant T = ``approach_s`` and at most the steering speed ``vmax``.
    """
    v = goal - x
    v *= 1.0 / approach_s
    np.maximum(v, -vmax, out=v)
    return np.minimum(v, vmax, out=v)


def movement_distribution(mu_bins: np.ndarray, sigma: float, hyp: np.ndarray) -> np.ndarray:
    """A Gaussian over the movement hypotheses around ``mu_bins`` (N,), normalised per row."""
    d = (hyp - np.asarray(mu_bins, dtype=np.float64)[:, None]) / sigma
    g = libm.exp(-0.5 * d * d)
    return g / g.sum(axis=1, keepdims=True)


#: :meth:`MovementTable.shared`'s tables by (σ, reach, hypotheses); a few per process.
_TABLES: dict[tuple[object, ...], MovementTable] = {}


class MovementTable:
    """:func:`movement_distribution` precomputed on a grid of 1/``STEPS`` bin, with its log.

    The per-tick path looks the two distributions (and ln P⁻ for eq. 4) up instead
    of evaluating 2 × 61 exponentials per agent; the mean is rounded to 1/16 bin
    (0.25 px/s), far below anything the command (whole bins) resolves.
    """

    STEPS = 16

    def __init__(self, sigma: float, hyp: np.ndarray, reach: float) -> None:
        self.lo = -float(reach)
        self._offset = self.lo * self.STEPS
        n = int(round(2 * reach * self.STEPS)) + 1
        mus = self.lo + np.arange(n) / self.STEPS
        self.p = movement_distribution(mus, sigma, hyp)
        self.logp = libm.log(np.maximum(self.p, 1e-300))
        self.last = n - 1
        # 0-d arrays of the constants: numpy converts a Python number anew in every
        # call (~0.15 µs each at N = 1), a 0-d array not; the float64 arithmetic is the same
        self._steps0, self._offset0 = np.array(float(self.STEPS)), np.array(self._offset)
        self._first0, self._last0 = np.array(0, dtype=np.int64), np.array(self.last)

    @classmethod
    def shared(cls, sigma: float, hyp: np.ndarray, reach: float) -> MovementTable:
        """The table of these arguments, built once per process and read-only after.

        Every SCL of a run's settings looks up the same table; a study of many short
        batches would otherwise build it per batch (about 30 ms each, 390 000 exps).
        """
        key = (float(sigma), float(reach), hyp.shape, hyp.tobytes())
        table = _TABLES.get(key)
        if table is None:
            table = cls(sigma, hyp, reach)
            table.p.setflags(write=False)
            table.logp.setflags(write=False)
            _TABLES[key] = table
        return table

    def index(self, mu_bins: np.ndarray) -> np.ndarray:
        """Row of the table nearest each mean (N,), clipped to the table."""
        x = mu_bins * self._steps0
        x -= self._offset0
        i = np.rint(x, out=x).astype(np.int64)
        np.maximum(i, self._first0, out=i)
        return np.minimum(i, self._last0, out=i)


def compensation_bias(
    bias: np.ndarray, drift_felt: np.ndarray, colour_speeds: np.ndarray
) -> np.ndarray:
    """The CCL strategy's compensation (px/s, signed) for the announced disturbance class.

    A colour announces a strength, not a direction (design §1). The strategy
    counters the announced strength in the direction of the felt push, once the
    felt drift is at least half the announced strength; before that it does not
    compensate (it cannot know which way). Unmarked and stochastic: no bias.
    """
    speed = colour_speeds.take(bias)  # 0 for none / stochastic, and then the bias is 0
    felt = np.abs(drift_felt) >= speed * _HALF
    push = np.sign(drift_felt)
    np.negative(push, out=push)
    push *= speed
    return np.where(felt, push, _ZERO)
