"""The SCL's drift estimate is a scalar Kalman filter; filterpy's KalmanFilter agrees.

The SCL smooths the MAP drift hypothesis of each tick with a one-dimensional
random-walk Kalman filter (process variance ``drift_q``, measurement variance
``drift_r``; docs/design.md §4.2). Its arithmetic is fused into the hot path, so this
test runs a real agent through a drift zone and feeds the same MAP sequence to
filterpy's textbook filter: estimates and variance must match tick for tick.
"""

from __future__ import annotations

import numpy as np
import pytest
from soclab.levels.engine import Engine
from soclab.levels.format import parse_level
from soclab.model.agent import SoCAgent
from soclab.model.params import ModelParams

filterpy_kalman = pytest.importorskip("filterpy.kalman")


def drift_level():
    return parse_level(
        {
            "level": {"id": "t_kalman", "length": 2400},
            "walls": {"left": [[250, 0], [250, 2400]], "right": [[550, 0], [550, 2400]]},
            "drift": [
                {"y0": 400, "y1": 1800, "direction": "right", "strength": 60, "marker": "none"}
            ],
        }
    )


@pytest.mark.parametrize("params", [ModelParams.baseline(), ModelParams.full(k=0.7, threshold=0.3)])
def test_drift_filter_matches_filterpy(params: ModelParams) -> None:
    level = drift_level()
    seeds = [4, 5]
    eng = Engine(level, len(seeds))
    obs = eng.reset(seeds)
    agent = SoCAgent(level, params, seeds)
    agent.reset(obs)
    scl = agent.scl
    filters = []
    for _ in seeds:
        kf = filterpy_kalman.KalmanFilter(dim_x=1, dim_z=1)
        kf.x = np.array([[scl.drift_bins[0]]])
        kf.P = np.array([[scl.drift_var]])
        kf.F = np.array([[1.0]])
        kf.H = np.array([[1.0]])
        kf.Q = np.array([[params.drift_q]])
        kf.R = np.array([[params.drift_r]])
        filters.append(kf)
    estimates = []
    for _ in range(int(level.duration * 60) - 5):
        eng.step(agent.act(obs))
        obs = eng.observe()
        for i, kf in enumerate(filters):
            kf.predict()
            kf.update(np.array([[scl.map_bin[i]]]))
            assert scl.drift_bins[i] == pytest.approx(kf.x[0, 0], rel=1e-9, abs=1e-9)
            assert float(scl.drift_var) == pytest.approx(kf.P[0, 0], rel=1e-9)
        estimates.append(scl.drift_estimate.copy())
    # the comparison saw the filter at work, not a constant: inside the rightward zone
    # the estimate rose well above zero
    assert np.max(estimates) > 20.0
