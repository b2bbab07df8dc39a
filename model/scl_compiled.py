"""The SCL's ticks through its compiled kernels (:mod:`model.scl_kernels`).

:func:`perceive_compiled` and :func:`infer_compiled` are what :meth:`SCL.perceive` and
:meth:`SCL.infer` run unless told otherwise: they pack the layer's state into the
arrays the kernels take, call the layer's own bound kernels and set the same
attributes the numpy reference sets. The kernels stay in a file of their own because
numba's cache notices a change only in the file of the function it compiled.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from soclab.common.kernels import BoundKernel
from soclab.model.belief import SMOOTHING, VAR_FLOOR
from soclab.model.movement import BIAS_STOCHASTIC
from soclab.model.npfast import count_nonzero
from soclab.model.scl_kernels import (
    O_F,
    O_K,
    O_PI,
    O_V_COMMAND,
    O_V_INT,
    O_V_REACT,
    O_V_STRAT,
    P_DRIFT_HAT,
    P_ERROR,
    P_PERCEIVED,
    P_X_HAT,
    S_INV_APPROACH,
    S_INV_BIN,
    S_OFFSET,
    S_SMOOTHING,
    S_STEPS,
    S_VAR_FLOOR,
    S_VMAX,
    S_WIDE_CLASS,
    infer_agents,
    perceive_agents,
)

if TYPE_CHECKING:
    from soclab.model.scl import SCL

_NONE_F, _NONE_B, _NONE_SQ = np.zeros(0), np.zeros(0, dtype=bool), np.zeros((0, 0))


def kernel_scalars(
    approach_s: float, vmax: float, inv_bin: float, steps: int, offset: float
) -> np.ndarray:
    """The inference kernel's scalars (``S_*``) for a layer with these settings."""
    out = np.zeros(8)
    out[S_INV_APPROACH], out[S_VMAX], out[S_INV_BIN] = 1.0 / approach_s, vmax, inv_bin
    out[S_STEPS], out[S_OFFSET] = steps, offset
    out[S_SMOOTHING], out[S_VAR_FLOOR], out[S_WIDE_CLASS] = SMOOTHING, VAR_FLOOR, BIAS_STOCHASTIC
    return out


def _bound(scl: SCL) -> tuple[BoundKernel, BoundKernel]:
    """The layer's own bound perception and inference kernels (made at its first tick)."""
    kernels = scl.__dict__.get("_bound_kernels")
    if kernels is None:
        kernels = scl._bound_kernels = (BoundKernel(perceive_agents), BoundKernel(infer_agents))
    return kernels


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def perceive_compiled(scl: SCL, x: np.ndarray, crashed: np.ndarray | None) -> None:
    """:meth:`SCL.perceive` through :func:`perceive_agents`; sets the same attributes.

    What comes from outside the layer (positions, crash marks, the motor's efference
    copy) is made C-ordered of the kernel's dtype first: the bound kernel checks no type.
    """
    noise = scl._pnoise.at(scl.t) if scl._pnoise is not None else _NONE_F
    if crashed is not None:
        scl._keys.restart(crashed)
    k0, k1 = scl._filter.gains()
    out = np.empty((4, scl.n))
    _bound(scl)[0](
        _f64(x),
        noise,
        _NONE_B if crashed is None else np.ascontiguousarray(crashed, dtype=np.bool_),
        np.ascontiguousarray(scl.efference_key, dtype=np.int64),
        scl.x_hat,
        scl.drift_hat,
        scl.course,
        scl._key_step,
        scl.dt,
        float(k0),
        float(k1),
        out,
    )
    scl.perceived_x, scl.error = out[P_PERCEIVED], out[P_ERROR]
    scl.x_hat, scl.drift_hat = out[P_X_HAT], out[P_DRIFT_HAT]


def infer_compiled(scl: SCL, goal: np.ndarray, bias: np.ndarray) -> None:
    """:meth:`SCL.infer` through :func:`infer_agents`; sets the same attributes of ``scl``."""
    n, tab = scl.n, scl._table
    if not scl.all_strategy:  # the baseline's goal is its own course
        goal = np.where(scl.has_strategy, goal, scl.course)
    scl.goal = goal
    pool = scl._pool
    if pool is not None:
        slot, pool_sq, pool_total = scl.t % pool.history, pool.sq, pool.total
        if pool.count < pool.history:  # (the pool's bookkeeping, as ErrorPool.push keeps it)
            pool.count += 1
            pool._scale = 1.0 / (pool.count * scl.n_hyp)
        pool_scale = pool._scale
    else:  # (a fixed K, π not logged: no pool; the kernel reads none of these)
        slot, pool_sq, pool_total, pool_scale = 0, _NONE_SQ, _NONE_F, 0.0
    h = scl.n_hyp
    dists = np.empty((3, n, h))
    out = np.empty((7, n))
    i_react = np.empty(n, dtype=np.int64)
    _bound(scl)[1](
        _f64(goal),
        scl.x_hat,
        scl.drift_hat,
        np.ascontiguousarray(bias, dtype=np.int64),
        scl.has_strategy,
        scl.dynamic,
        scl.k_fixed,
        scl.post,
        scl._ktables,
        scl._kscalars,
        tab.last,
        scl.colour_speeds,
        bool(count_nonzero(bias)) and scl.any_strategy,
        pool is not None,
        pool_sq,
        pool_total,
        slot,
        pool_scale,
        scl._bin_speeds,
        dists[0],
        dists[1],
        dists[2],
        i_react,
        out,
    )
    scl.p_top, scl.p_bottom, scl.post, scl._i_react = dists[0], dists[1], dists[2], i_react
    scl.v_intended, scl.v_reaction = out[O_V_INT], out[O_V_REACT]
    if scl.any_strategy:
        scl.v_strategy = out[O_V_STRAT]
    scl.k, scl.v_command = out[O_K], out[O_V_COMMAND]
    # F and π of the agents with a dynamic K; a fixed K's are computed when first asked
    scl._F = scl._pi = None
    if scl.all_dynamic:
        scl._F, scl._pi = out[O_F], out[O_PI]
