"""What the model reads off an observation, compiled: one loop over the agents per call.

:class:`soclab.model.perception.Vision` keeps its numpy methods as the reference and calls
these kernels unless told otherwise (``Vision(compiled=False)``, ``SOCLAB_KERNELS=numpy``).
Each does per agent what the reference does on whole arrays — the same comparisons, the
same first index on ties (numpy's ``argmin``) and the same float64 operations in the same
order — so both give the same numbers (tests/test_model_compiled.py); no agent's result
depends on another's. numba's cache notices a change only in the file of the function it
compiled, so these kernels call nothing outside this file.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Rows of :func:`formation_agents`' outputs: floats (xmin, xmax, free_x), ints (code, lead).
F_XMIN, F_XMAX, F_FREE_X = range(3)
I_CODE, I_LEAD = range(2)


@njit(cache=True, error_model="numpy")
def clip_goal_agents(
    x: np.ndarray,
    wall_left: np.ndarray,
    wall_right: np.ndarray,
    r0: int,
    r1: int,
    pad: float,
    goal: np.ndarray,
    out: np.ndarray,
) -> None:
    """:meth:`Vision.clip_goal` per agent, over the rows r0 .. r1 - 1 (the look-ahead)."""
    for i in range(x.size):
        lo, hi = wall_left[i, r0], wall_right[i, r0]
        for r in range(r0 + 1, r1):
            lo, hi = max(lo, wall_left[i, r]), min(hi, wall_right[i, r])
        lo, hi = (x[i] + lo) + pad, (x[i] + hi) - pad
        out[i] = 0.5 * (lo + hi) if lo > hi else min(max(goal[i], lo), hi)


@njit(cache=True, error_model="numpy")
def marker_ahead_agents(marker: np.ndarray, r0: int, out: np.ndarray) -> None:
    """:meth:`Vision.marker_ahead` per agent: the first marked row from r0 on, else 0."""
    for i in range(marker.shape[0]):
        code = 0
        for r in range(r0, marker.shape[1]):
            if marker[i, r] > 0:
                code = marker[i, r]
                break
        out[i] = code


@njit(cache=True, error_model="numpy")
def formation_agents(
    x: np.ndarray,
    wall_left: np.ndarray,
    wall_right: np.ndarray,
    obstacles: np.ndarray,
    mask: np.ndarray,
    ids: np.ndarray,
    rows_dy: np.ndarray,
    r0: int,
    ship_row: int,
    half_h: float,
    consts: np.ndarray,
    out_f: np.ndarray,
    out_i: np.ndarray,
) -> None:
    """:meth:`Vision.formation` (with :meth:`Vision.cone_ahead`) per agent.

    ``consts`` holds the lane centres (3), the lane bits (3), ``FORMATION_DY``,
    ``CONE_NARROWING`` and the cone's code. Writes the rows of ``out_f`` and ``out_i``.
    """
    centre, bits = consts[0:3], consts[3:6]
    form_dy, narrowing, code_cone = consts[6], consts[7], np.int64(consts[8])
    n_rows, m = wall_left.shape[1], mask.shape[1]
    dy_a = np.empty(m)
    for i in range(x.size):
        xi = x[i]
        # the cone: the narrowest visible row ahead (the first, on ties) and the widest
        narrow, w_min = r0, wall_right[i, r0] - wall_left[i, r0]
        w_max = w_min
        for r in range(r0 + 1, n_rows):
            w = wall_right[i, r] - wall_left[i, r]
            if w < w_min:
                narrow, w_min = r, w
            w_max = max(w_max, w)
        cone = w_max - w_min > narrowing
        gap_x = xi + 0.5 * (wall_left[i, narrow] + wall_right[i, narrow])
        # the obstacles not yet passed, and the nearest of them (the first, on ties)
        has_obst, nearest = False, 0
        for k in range(m):
            ahead = mask[i, k] and obstacles[i, k, 1] >= -(obstacles[i, k, 2] + half_h)
            dy_a[k] = obstacles[i, k, 1] if ahead else np.inf
            has_obst = has_obst or ahead
            if dy_a[k] < dy_a[nearest]:
                nearest = k
        if has_obst:  # the formation's lanes, in the corridor at its height
            y_lead = dy_a[nearest]
            ri, best = 0, abs(rows_dy[0] - y_lead)
            for r in range(1, n_rows):
                d = abs(rows_dy[r] - y_lead)
                if d < best:
                    ri, best = r, d
            lo, hi = wall_left[i, ri], wall_right[i, ri]
            third = (hi - lo) * (1.0 / 3.0)
            code, x_lo, x_hi = np.int64(0), np.inf, -np.inf
            for k in range(m):
                if dy_a[k] <= y_lead + form_dy:
                    dx = obstacles[i, k, 0]
                    lane = np.int64(dx >= lo + third) + np.int64(dx > hi - third)
                    code |= np.int64(bits[lane])
                    x_lo, x_hi = min(x_lo, dx), max(x_hi, dx)
            out_f[F_XMIN, i], out_f[F_XMAX, i] = xi + x_lo, xi + x_hi
            out_i[I_LEAD, i] = ids[i, nearest]
            cone = False
        else:
            lo, hi = wall_left[i, ship_row], wall_right[i, ship_row]
            code = np.int64(0)
            out_f[F_XMIN, i], out_f[F_XMAX, i] = xi, xi
            out_i[I_LEAD, i] = -1
        # the free lane nearest to the ship (none: the ship's own x)
        free, best, blocked_all = 0, np.inf, True
        for k in range(3):
            c = lo + (hi - lo) * centre[k]
            blocked = (code & np.int64(bits[k])) > 0
            blocked_all = blocked_all and blocked
            d = np.inf if blocked else abs(c)
            if k == 0 or d < best:
                free, best = k, d
        c_free = lo + (hi - lo) * centre[free]
        free_x = xi + (0.0 if blocked_all else c_free)
        out_i[I_CODE, i] = code_cone if cone else code
        out_f[F_FREE_X, i] = gap_x if cone else free_x
