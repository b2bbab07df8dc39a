"""The compiled model step equals the numpy reference, bit for bit, tick for tick.

On the six paper levels, noise-free and with the model's sensorimotor noise, a mixed batch
(the full model with a fixed K and with the dynamic K of eq. 2, and the baseline) and a
lone dynamic-K agent run once with the numpy reference (``SOCLAB_KERNELS=numpy``: engine
and SCL) and once compiled; every per-tick internal (design §4.5), every engine frame, the
events and the probe answers must be equal, value for value. The equation kernels are
checked against the reference functions of model/belief.py on their own, too; and runs
without recorded internals, where a fixed K keeps no error pool.
"""

from __future__ import annotations

import numpy as np
import pytest
from soclab.common.kernels import ENV
from soclab.levels.registry import PAPER_LEVELS, load_level
from soclab.model import belief
from soclab.model import scl_kernels as sk
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate

from tests.cases import paper_level_cases

MIXED = [ModelParams.full(k=0.5), ModelParams.baseline(), ModelParams.full(k=None)]


def run(level, params, seeds, kernels: str, monkeypatch):
    monkeypatch.setenv(ENV, kernels)
    return simulate(level, params, seeds, record_internals=True, record_frames=True)


# quick subset: the stochastic drift with noise, an unmarked drift noise-free
@pytest.mark.parametrize(
    ("level_id", "noise"), paper_level_cases({("c", True), ("e", False)}, ("noise-free", "noise"))
)
def test_compiled_model_equals_the_numpy_model_tick_for_tick(level_id, noise, monkeypatch):
    level = load_level(level_id)
    for params, seeds in ((MIXED, [0, 1, 2]), (MIXED[2], [5])):
        if not noise:
            params = (
                [p.without_noise() for p in params]
                if isinstance(params, list)
                else params.without_noise()
            )
        ref = run(level, params, seeds, "numpy", monkeypatch)
        fast = run(level, params, seeds, "compiled", monkeypatch)
        assert set(ref.traces) == set(fast.traces)
        for k, v in ref.traces.items():
            np.testing.assert_array_equal(fast.traces[k], v, err_msg=f"trace {k}")
        for k, v in ref.frames.items():
            np.testing.assert_array_equal(fast.frames[k], v, err_msg=f"frame {k}")
        assert fast.events == ref.events and fast.probes == ref.probes
        assert fast.summary() == ref.summary()
        # the runs do decide: keys are pressed and the SoC moves
        assert np.count_nonzero(ref.frames["input"]) > 0
        assert np.ptp(ref.traces["ll_soc"]) > 0


@pytest.mark.parametrize(
    "level_id",
    [pytest.param(lv, marks=() if lv[0] == "d" else pytest.mark.slow) for lv in PAPER_LEVELS],
)
def test_compiled_model_without_internals_equals_numpy(level_id, monkeypatch):
    """Without recorded internals a fixed K keeps no error pool (eq. 3 is not needed): a
    batch and a lone agent of fixed K, noisy, run the same frames, events and summary."""
    level = load_level(level_id)
    fixed = [ModelParams.full(k=0.3), ModelParams.full(k=0.7)]
    for params, seeds in ((fixed, [3, 4]), (fixed[0], [6])):
        out = {}
        for kernels in ("numpy", "compiled"):
            monkeypatch.setenv(ENV, kernels)
            out[kernels] = simulate(level, params, seeds, record_frames=True)
        ref, fast = out["numpy"], out["compiled"]
        for k, v in ref.frames.items():
            np.testing.assert_array_equal(fast.frames[k], v, err_msg=f"frame {k}")
        assert fast.events == ref.events and fast.probes == ref.probes
        assert fast.summary() == ref.summary()
        assert np.count_nonzero(ref.frames["input"]) > 0


@pytest.mark.parametrize("n", [1, 5, 8, 61, 128, 129, 300])
def test_pairwise_sum_is_numpys_sum(n):
    a = (
        np.random.Generator(np.random.PCG64(n)).random((50, n))
        * 10.0 ** np.arange(-25, 25)[:, None]
    )
    ref = np.add.reduce(a, axis=1)
    assert all(sk.pairwise_sum(row) == ref[i] for i, row in enumerate(a))


def test_equation_kernels_equal_their_reference_functions():
    rng = np.random.Generator(np.random.PCG64(4))
    p = rng.random((40, 2, 61))
    p /= p.sum(axis=2, keepdims=True)
    top, bottom = p[:, 0], p[:, 1]
    logb = np.log(bottom)
    work = np.empty(61)
    F = belief.free_energy(top, bottom, logb)
    assert all(sk.free_energy_4(top[i], logb[i], work) == F[i] for i in range(40))  # eq. 4
    var = rng.random(40) * 1e-3
    var[0] = 0.0  # the floor
    pi = belief.precision(var)
    assert all(sk.precision_3(var[i], belief.VAR_FLOOR) == pi[i] for i in range(40))  # eq. 3
    K = belief.kalman_gain(np.append(F, [0.0, -1.0]), np.append(pi, [0.0, 0.5]))
    Fx, pix = np.append(F, [0.0, -1.0]), np.append(pi, [0.0, 0.5])
    assert all(sk.kalman_gain_2(Fx[i], pix[i]) == K[i] for i in range(42))  # eq. 2
    post = belief.update(top, bottom, K[:40])
    out = np.empty(61)
    for i in range(40):  # eq. 1
        sk.update_1(top[i], bottom[i], K[i], belief.SMOOTHING, out)
        assert np.array_equal(out, post[i])


@pytest.mark.parametrize("level_id", ["b", "d", "a"])
def test_compiled_perception_equals_numpy_for_ships_anywhere(level_id):
    """Ships at random heights and positions (so that in one batch some see obstacles
    ahead and others not): every Vision reading equals the reference, and each ship's
    reading equals the one it gets alone."""
    from soclab.levels.engine import Engine
    from soclab.model.perception import Vision

    level = load_level(level_id)
    n = 400
    e = Engine(level, n)
    e.reset(list(range(n)))
    rng = np.random.Generator(np.random.PCG64(7))
    e.y = rng.uniform(level.start_y, level.length, n)
    e.x = 0.5 * (e.left.x_at(e.y) + e.right.x_at(e.y)) + rng.uniform(-80, 80, n)
    obs = e.observe()
    args = (obs.rows_dy, 150.0, level.hull_width / 2, level.hull_height / 2, 10.0)
    ref, fast = Vision(*args, compiled=False), Vision(*args, compiled=True)
    goal = obs.x + rng.uniform(-300, 300, n)
    np.testing.assert_array_equal(fast.clip_goal(obs, goal), ref.clip_goal(obs, goal))
    np.testing.assert_array_equal(fast.marker_ahead(obs), ref.marker_ahead(obs))
    f_ref, f_fast = ref.formation(obs), fast.formation(obs)
    for k in f_ref:
        np.testing.assert_array_equal(f_fast[k], f_ref[k], err_msg=k)
        assert f_fast[k].dtype == f_ref[k].dtype, k
    if level.obstacles:
        lead = f_ref["lead_id"]
        assert (lead >= 0).any() and (lead < 0).any()  # both kinds of ship in the batch
    for i in rng.choice(n, 25, replace=False):  # each ship alone reads what it read in the batch
        one = type(obs)(
            **{
                f: (v[i : i + 1] if isinstance(v, np.ndarray) and f != "rows_dy" else v)
                for f, v in vars(obs).items()
            }
        )
        alone = ref.formation(one)
        for k in f_ref:
            assert alone[k][0] == f_ref[k][i], (k, i)
