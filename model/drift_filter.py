"""The SCL forward model's drift estimate: a Kalman filter on (x, d) (paper §3.2).

The forward model's state estimate is one job, apart from the SCL's per-tick loop.
§3.2 has the SCL infer "a force … from the deviation to the predicted action's
consequence"; this filter is that inference (docs/design.md §4.2, model/NOTES.md).
"""

from __future__ import annotations

import numpy as np

#: Measurement variance floor of the drift filter (px²): perception without noise is exact.
R_FLOOR = 1e-4


class DriftFilter:
    """The forward model's state estimate (x, d) with a Kalman filter (§3.2, "inferred force").

    State: position x (px) and the deviating force d (px/s, a drift). Prediction:
    x⁻ = x̂ + (u · steer + d̂) dt from the key the SCL believes it pressed; the
    perceived x corrects both. Measurement variance = the agent's own perceptual
    noise (floored at ``R_FLOOR``), process variance ``drift_q`` on d. Gains do
    not depend on the data, so one 2×2 covariance serves the whole batch.
    """

    def __init__(self, dt: float, r: float, q: float) -> None:
        self.dt, self.r, self.q = dt, max(r, R_FLOOR), q
        self.cov = np.diag([self.r, 1e4])
        self._steady: tuple[float, float] | None = None

    def gains(self) -> tuple[float | np.ndarray, float | np.ndarray]:
        """Advance the covariance by one tick; the (position, drift) gains of this tick.

        Once converged the gains are returned as 0-d arrays (the same float64 values),
        which the per-tick arithmetic takes without converting a Python float each time.
        """
        if self._steady is not None:
            return self._steady
        dt, c = self.dt, self.cov
        p00 = c[0, 0] + 2 * dt * c[0, 1] + dt * dt * c[1, 1]
        p01 = c[0, 1] + dt * c[1, 1]
        p11 = c[1, 1] + self.q
        s = p00 + self.r
        k0, k1 = p00 / s, p01 / s
        cov = np.array([[(1 - k0) * p00, (1 - k0) * p01], [(1 - k0) * p01, p11 - k1 * p01]])
        if np.array_equal(cov, self.cov):  # converged: the gains stay as they are
            self._steady = (np.array(k0), np.array(k1))
        self.cov = cov
        return k0, k1
