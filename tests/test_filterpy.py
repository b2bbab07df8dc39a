"""The SCL's forward model is a two-state Kalman filter; filterpy's KalmanFilter agrees.

The SCL infers the deviating force (drift) with a Kalman filter over (position,
drift): it predicts the perceived x from the key its efference copy says it pressed
and corrects both from the perceived x (process variance ``drift_q`` on the drift,
measurement variance = the agent's perceptual noise; model/NOTES.md, "The inferred
deviating force"). This
test runs a real agent through a drift zone and feeds the same keys and perceived
positions to filterpy's textbook filter: estimates must match tick for tick.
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
    dt, step = scl.dt, scl.steer * scl.dt
    r = max(params.perception_noise**2, 1e-4)
    filters = []
    for i in range(len(seeds)):
        kf = filterpy_kalman.KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
        kf.x = np.array([[obs.x[i]], [0.0]])
        kf.P = np.diag([r, 1e4])
        kf.F = np.array([[1.0, dt], [0.0, 1.0]])
        kf.B = np.array([[step], [0.0]])
        kf.H = np.array([[1.0, 0.0]])
        kf.Q = np.diag([0.0, params.drift_q])
        kf.R = np.array([[r]])
        filters.append(kf)
    estimates = []
    for _ in range(int(level.duration * 60) - 5):
        key = scl.efference_key.copy()  # the key the forward model will predict with
        eng.step(agent.act(obs))
        obs = eng.observe()
        for i, kf in enumerate(filters):
            kf.predict(u=np.array([[key[i]]]))
            kf.update(np.array([[scl.perceived_x[i]]]))
            assert scl.x_hat[i] == pytest.approx(kf.x[0, 0], rel=1e-9, abs=1e-7)
            assert scl.drift_hat[i] == pytest.approx(kf.x[1, 0], rel=1e-7, abs=1e-6)
        estimates.append(scl.drift_estimate.copy())
    # the comparison saw the filter at work, not a constant: inside the rightward zone
    # the estimate rose well above zero
    assert np.max(estimates) > 20.0
