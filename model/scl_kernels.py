"""The SCL's perception and inference (eq. 1–4), compiled: one loop over the agents each.

:meth:`soclab.model.scl.SCL.perceive` and :meth:`~soclab.model.scl.SCL.infer` are the
reference, in numpy on whole arrays with the equation functions of :mod:`model.belief`
and :mod:`model.movement`; unless told otherwise (``SCL(compiled=False)`` or
``SOCLAB_KERNELS=numpy``) they hand the tick to :func:`perceive_agents` and
:func:`infer_agents` (called from :mod:`model.scl_compiled`), which do per agent what
the reference does per array, in the same order of float64 operations — a sum over the 61 hypotheses is numpy's pairwise sum
(:func:`pairwise_sum`) — so both give the same numbers bit for bit
(tests/test_model_compiled.py). Each equation is one small function here, named after
its reference and citing its number; no number of one agent depends on another agent.

numba keeps the compiled kernels (``cache=True``) in the package's ``__pycache__``, else
in the user's cache directory, or where ``NUMBA_CACHE_DIR`` points. Its cache notices a
change only in the file of the function it compiled, so every function the kernel calls
lives in this file. The helpers are left to LLVM to inline, not inlined by numba
(``inline="always"``), and rows are copied element by element: with numba's own
inlining and rows assigned whole (whose shape-mismatch error message numba compiles)
compiling the engine's and the model's kernels from an empty cache took 21–22 s of CPU
instead of 17–19 s, for no measurable gain per tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Rows of the inference kernel's per-agent float outputs.
O_V_INT, O_V_STRAT, O_V_REACT, O_K, O_F, O_PI, O_V_COMMAND = range(7)
#: Entries of the inference kernel's scalars (``model.scl_compiled.kernel_scalars``).
#: The constants of model/belief.py and model/movement.py go in as values: numba's
#: cache would keep a module constant of another file as it was when it compiled.
S_INV_APPROACH, S_VMAX, S_INV_BIN, S_STEPS, S_OFFSET, S_SMOOTHING, S_VAR_FLOOR = range(7)
S_WIDE_CLASS = 7
#: Rows of the perception kernel's outputs.
P_PERCEIVED, P_ERROR, P_X_HAT, P_DRIFT_HAT = range(4)


@njit(cache=True, error_model="numpy")
def _pairwise_block(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's sum of a[lo : lo + n] for n <= 128: 8 interleaved partial sums, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        j = lo + i
        r0, r1, r2, r3 = r0 + a[j], r1 + a[j + 1], r2 + a[j + 2], r3 + a[j + 3]
        r4, r5, r6, r7 = r4 + a[j + 4], r5 + a[j + 5], r6 + a[j + 6], r7 + a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, error_model="numpy")
def pairwise_sum(a: np.ndarray) -> float:
    """Σ a as numpy's ``add.reduce`` sums a contiguous row (the same rounding, so the same
    float64 result): blocks of up to 128 entries, above that the two halves (a multiple of
    8 first) summed apart and added (:func:`_pairwise_tree`)."""
    if a.size <= 128:  # (the SCL's 61 hypotheses)
        return _pairwise_block(a, 0, a.size)
    return _pairwise_tree(a)


@njit(cache=True, error_model="numpy")
def _pairwise_tree(a: np.ndarray) -> float:
    """:func:`pairwise_sum` above 128 entries. The halving runs on an explicit stack: numba's
    cache cannot hold a recursive function."""
    n = a.size
    depth = 64  # halvings of at most 2**63 entries
    lo_s = np.empty(depth, dtype=np.int64)
    n_s = np.empty(depth, dtype=np.int64)
    stage = np.zeros(depth, dtype=np.int64)  # 0 new, 1 left half summed, 2 both
    left = np.empty(depth)
    top, lo_s[0], n_s[0], result = 0, 0, n, 0.0
    while top >= 0:
        m = n_s[top]
        if m <= 128 or stage[top] == 2:
            val = _pairwise_block(a, lo_s[top], m) if m <= 128 else left[top] + result
            top -= 1
            if top >= 0 and stage[top] == 1:  # the left half: keep it, sum the right one
                left[top], stage[top] = val, 2
                n2 = n_s[top] // 2
                n2 -= n2 % 8
                top += 1
                lo_s[top], n_s[top], stage[top] = lo_s[top - 1] + n2, n_s[top - 1] - n2, 0
            else:
                result = val
        else:  # split: sum the left half first
            n2 = m // 2
            n2 -= n2 % 8
            stage[top] = 1
            top += 1
            lo_s[top], n_s[top], stage[top] = lo_s[top - 1], n2, 0
    return result


@njit(cache=True, error_model="numpy")
def copy_row(src: np.ndarray, j: int, dst: np.ndarray, i: int) -> None:
    """dst[i] = src[j], element by element: a row assigned whole compiles numba's
    shape-mismatch error message, several seconds of every cold start."""
    for h in range(dst.shape[1]):
        dst[i, h] = src[j, h]


@njit(cache=True, error_model="numpy")
def intended_velocity_1(goal: float, x: float, inv_approach: float, vmax: float) -> float:
    """:func:`model.movement.intended_velocity` for one agent: (goal − x) / T, saturated."""
    v = (goal - x) * inv_approach
    return min(max(v, -vmax), vmax)


@njit(cache=True, error_model="numpy")
def table_index_1(mu_bins: float, steps: float, offset: float, last: int) -> int:
    """:meth:`model.movement.MovementTable.index` for one mean."""
    i = np.int64(np.rint(mu_bins * steps - offset))
    return min(max(i, 0), last)


@njit(cache=True, error_model="numpy")
def compensation_bias_1(bias: int, drift_felt: float, colour_speeds: np.ndarray) -> float:
    """:func:`model.movement.compensation_bias` for one agent."""
    speed = colour_speeds[bias]
    if abs(drift_felt) >= speed * 0.5:
        return -np.sign(drift_felt) * speed
    return 0.0


@njit(cache=True, error_model="numpy")
def free_energy_4(p_top: np.ndarray, log_p_bottom: np.ndarray, work: np.ndarray) -> float:
    """Eq. 4, F = H(P⁺) + D_KL(P⁺ ‖ P⁻) = −Σ P⁺ ln P⁻ (:func:`model.belief.free_energy`)."""
    for h in range(p_top.size):
        work[h] = p_top[h] * log_p_bottom[h]
    return -pairwise_sum(work)


@njit(cache=True, error_model="numpy")
def precision_3(var: float, floor: float) -> float:
    """Eq. 3, π = ln(1 / σ²(P⁻ − P⁺)), σ² floored (:func:`model.belief.precision`)."""
    return -np.log(max(var, floor))


@njit(cache=True, error_model="numpy")
def kalman_gain_2(F: float, pi: float) -> float:
    """Eq. 2, K = F / (F + π) in [0, 1], 0.5 for F + π = 0 (:func:`model.belief.kalman_gain`)."""
    den = F + pi
    k = 0.5 if den == 0 else F / den
    return min(max(k, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def update_1(
    p_top: np.ndarray, p_bottom: np.ndarray, K: float, smoothing: float, out: np.ndarray
) -> None:
    """Eq. 1, P = P⁺ + K (P⁻ − P⁺), smoothed and renormalised (:func:`model.belief.update`)."""
    k = min(max(K, 0.0), 1.0)
    for h in range(p_top.size):
        out[h] = (p_bottom[h] - p_top[h]) * k + p_top[h] + smoothing
    s = pairwise_sum(out)
    for h in range(out.size):
        out[h] /= s


@njit(cache=True, error_model="numpy")
def perceive_agents(
    x: np.ndarray,
    noise: np.ndarray,
    crashed: np.ndarray,
    efference_key: np.ndarray,
    x_hat: np.ndarray,
    drift_hat: np.ndarray,
    course: np.ndarray,
    key_step: float,
    dt: float,
    k0: float,
    k1: float,
    out: np.ndarray,
) -> None:
    """:meth:`SCL.perceive` for every agent: the perceived x, the forward model's prediction
    from the efference copy, its error and the drift filter's correction (gains k0, k1).

    ``noise`` is this tick's perception noise (empty: none), ``crashed`` the agents just
    put back (empty: none; their jump is no evidence of a force, and their course is
    where they were put). Writes the rows of ``out`` (``P_*``); ``course`` in place.
    """
    has_noise, has_crash = noise.size > 0, crashed.size > 0
    for i in range(x.size):
        xi = x[i] + noise[i] if has_noise else x[i]
        x_pred = efference_key[i] * key_step + x_hat[i] + drift_hat[i] * dt
        err = xi - x_pred
        if has_crash and crashed[i]:
            err, x_pred = 0.0, xi
            course[i] = xi
        out[P_PERCEIVED, i], out[P_ERROR, i] = xi, err
        out[P_X_HAT, i] = err * k0 + x_pred
        out[P_DRIFT_HAT, i] = err * k1 + drift_hat[i]


@njit(cache=True, error_model="numpy")
def infer_agents(
    goal: np.ndarray,
    x_hat: np.ndarray,
    drift_hat: np.ndarray,
    bias: np.ndarray,
    has_strategy: np.ndarray,
    dynamic: np.ndarray,
    k_fixed: np.ndarray,
    post_prev: np.ndarray,
    tables: tuple,
    scalars: np.ndarray,
    last: int,
    colour_speeds: np.ndarray,
    marked: bool,
    track: bool,
    pool_sq: np.ndarray,
    pool_total: np.ndarray,
    slot: int,
    pool_scale: float,
    bin_speeds: np.ndarray,
    p_top: np.ndarray,
    p_bottom: np.ndarray,
    post: np.ndarray,
    i_react: np.ndarray,
    out: np.ndarray,
) -> None:
    """:meth:`SCL.infer` for every agent (the strategy P⁺ or the empirical prior, the
    reaction P⁻, the error pool, eq. 4, 3, 2 and 1, the posterior mean movement).

    ``goal`` is the goal already resolved (the baseline's own course). Writes ``p_top``,
    ``p_bottom``, ``post`` (N, H), ``i_react`` and the rows of ``out`` (``O_*``); if
    ``track``, adds each agent's squared error to its slot of the pool (``pool_sq``,
    ``pool_total``; a fixed K without logged π keeps no pool and never reads them).
    """
    p_tab, logp_tab, p_wide = tables
    inv_approach, vmax, inv_bin = scalars[S_INV_APPROACH], scalars[S_VMAX], scalars[S_INV_BIN]
    steps, offset = scalars[S_STEPS], scalars[S_OFFSET]
    smoothing, var_floor = scalars[S_SMOOTHING], scalars[S_VAR_FLOOR]
    wide_class = np.int64(scalars[S_WIDE_CLASS])
    n_hyp = bin_speeds.size
    work = np.empty(n_hyp)
    for i in range(goal.size):
        v_int = intended_velocity_1(goal[i], x_hat[i], inv_approach, vmax)
        v_react = v_int - drift_hat[i]  # reaction: compensating the inferred force
        ir = table_index_1(v_react * inv_bin, steps, offset, last)
        i_react[i] = ir
        copy_row(p_tab, ir, p_bottom, i)
        v_strat = np.nan
        if has_strategy[i]:
            v_strat = v_int  # the strategy's movement: the goal-directed one, ...
            if marked:  # ... plus the CCL's compensation bias for the assumed class
                v_strat = v_int + compensation_bias_1(bias[i], drift_hat[i], colour_speeds)
            i_s = table_index_1(v_strat * inv_bin, steps, offset, last)
            if marked and bias[i] == wide_class:
                copy_row(p_wide, i_s, p_top, i)
            else:
                copy_row(p_tab, i_s, p_top, i)
        else:  # no CCL: the empirical prior (the SCL's last posterior)
            copy_row(post_prev, i, p_top, i)
        if track:  # the prediction error's squares into the pool (eq. 3's variance)
            for h in range(n_hyp):
                d = p_bottom[i, h] - p_top[i, h]
                work[h] = d * d
            sq = pairwise_sum(work)
            pool_total[i] += sq - pool_sq[i, slot]
            pool_sq[i, slot] = sq
        F = pi = np.nan
        K = k_fixed[i]
        if dynamic[i]:
            F = free_energy_4(p_top[i], logp_tab[ir], work)  # eq. 4
            pi = precision_3(pool_total[i] * pool_scale, var_floor)  # eq. 3
            K = kalman_gain_2(F, pi)  # eq. 2
        update_1(p_top[i], p_bottom[i], K, smoothing, post[i])  # eq. 1
        for h in range(n_hyp):
            work[h] = post[i, h] * bin_speeds[h]
        out[O_V_INT, i], out[O_V_STRAT, i], out[O_V_REACT, i] = v_int, v_strat, v_react
        out[O_K, i], out[O_F, i], out[O_PI, i] = K, F, pi
        out[O_V_COMMAND, i] = pairwise_sum(work)  # the posterior mean movement
