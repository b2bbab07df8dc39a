"""The engine's step and observation, compiled: one loop over the ships per tick.

:class:`~soclab.levels.engine.Engine` keeps its numpy step and observation as the
reference and calls these kernels unless told otherwise (``compiled=False``, or
``SOCLAB_KERNELS=numpy``; :func:`soclab.common.kernels.use_compiled`). For one ship the
numpy version pays for each of its ~60 array operations a call, while here a tick is one
call. Each kernel does per ship what the reference does per array, in the same order of
float64 operations, so both give the same numbers bit for bit
(tests/test_engine_compiled.py steps both tick for tick). Every ship's numbers come only
from its own row, so a ship's trajectory is the same in any batch.

numba compiles the kernels on their first call and keeps them (``cache=True``) in the
package's ``__pycache__`` (where that is not writable, in the user's cache directory), or
where ``NUMBA_CACHE_DIR`` points.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Index of each constant in the float vector the step kernel takes (``Engine._kconst``).
C_STEER, C_DT, C_DY, C_LENGTH, C_HALF_W, C_HALF_H, C_SUSPEND, C_REACH = range(8)
#: Rows of the step kernel's output blocks: floats (x, y, drift), ints (input, probe,
#: zone) and flags (crash, suspended, zone_changed, terminated, truncated).
F_X, F_Y, F_DRIFT = range(3)
I_INPUT, I_PROBE, I_ZONE = range(3)
B_CRASH, B_SUSPENDED, B_ZONE_CHANGED, B_TERMINATED, B_TRUNCATED = range(5)


# ---------------------------------------------------------------- geometry
# levels/geometry.py's tests for one ship at a time. Each follows the vectorised version
# operation for operation, so that both give the same float64 results bit for bit. They
# live in this module with the kernels that call them because numba's cache notices a
# change only in the file of the function it compiled, not in the files of its callees;
# they are inlined into the kernels (inline="always": a call each would cost a third of
# the step at a batch of 1000).


@njit(cache=True, error_model="numpy", inline="always")
def search_left(a: np.ndarray, v: float) -> int:
    """np.searchsorted(a, v, side="left") for sorted a: the first i with a[i] >= v."""
    lo, hi = 0, a.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, error_model="numpy", inline="always")
def search_right_in(a: np.ndarray, lo: int, hi: int, v: float) -> int:
    """lo + np.searchsorted(a[lo:hi], v, side="right") for sorted a[lo:hi]: the first i in
    [lo, hi) with a[i] > v, else hi."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] <= v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, error_model="numpy", inline="always")
def search_right(a: np.ndarray, v: float) -> int:
    """np.searchsorted(a, v, side="right") for sorted a: the first i with a[i] > v."""
    return search_right_in(a, 0, a.size, v)


@njit(cache=True, error_model="numpy", inline="always")
def wall_walk(y: float, ys: np.ndarray, j: int) -> int:
    """The last vertex at or below y (-1: none), walking up from vertex j (at or below it)."""
    n = ys.size
    while j + 1 < n and ys[j + 1] <= y:
        j += 1
    return j


@njit(cache=True, error_model="numpy", inline="always")
def wall_x_seg(y: float, ys: np.ndarray, xs: np.ndarray, j: int) -> float:
    """x of the wall at y, given j = :func:`wall_walk` (y): the formula of np.interp."""
    n = ys.size
    if y != y:  # NaN in, NaN out
        return y
    if j < 0:  # below the first vertex
        return xs[0]
    if j >= n - 1:  # at or above the last
        return xs[n - 1]
    if ys[j] == y:
        return xs[j]
    # np.interp retries from the upper vertex when this gives NaN, which needs an infinite
    # slope times 0: here ys[j] < y < ys[j + 1] and the walls are finite, so it cannot
    # (and the check alone would cost as much as the rest of the look-up)
    slope = (xs[j + 1] - xs[j]) / (ys[j + 1] - ys[j])
    return slope * (y - ys[j]) + xs[j]


@njit(cache=True, error_model="numpy", inline="always")
def wall_x(y: float, ys: np.ndarray, xs: np.ndarray) -> float:
    """:meth:`WallProfile.x_at` for one y, computed as np.interp computes it."""
    return wall_x_seg(y, ys, xs, search_right(ys, y) - 1)


@njit(cache=True, error_model="numpy", inline="always")
def wall_extreme(y0: float, y1: float, ys: np.ndarray, xs: np.ndarray, take_max: bool) -> float:
    """:meth:`WallProfile.extreme_over` for one span [y0, y1]."""
    j0 = search_right(ys, y0) - 1
    j1 = wall_walk(y1, ys, j0)
    a, b = wall_x_seg(y0, ys, xs, j0), wall_x_seg(y1, ys, xs, j1)
    out = max(a, b) if take_max else min(a, b)
    # the vertices inside the closed span (both points of a horizontal step at y0, too)
    for j in range(search_left(ys, y0), j1 + 1):
        out = max(out, xs[j]) if take_max else min(out, xs[j])
    return out


@njit(cache=True, error_model="numpy", inline="always")
def hull_hits(
    cx: float,
    cy: float,
    half_w: float,
    half_h: float,
    lys: np.ndarray,
    lxs: np.ndarray,
    rys: np.ndarray,
    rxs: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    orad: np.ndarray,
    reach: float,
    candidates: int,
) -> bool:
    """:func:`rect_hits_walls` or :meth:`ObstacleSet.hits_rect` for one hull."""
    y0, y1 = cy - half_h, cy + half_h
    if cx - half_w < wall_extreme(y0, y1, lys, lxs, True):
        return True
    if cx + half_w > wall_extreme(y0, y1, rys, rxs, False):
        return True
    n = oy.size
    if n == 0:
        return False
    i = search_left(oy, cy - reach)
    for k in range(candidates):
        if i + k >= n:
            break
        j = i + k
        dx = max(abs(ox[j] - cx) - half_w, 0.0)
        dy = max(abs(oy[j] - cy) - half_h, 0.0)
        if dx * dx + dy * dy < orad[j] * orad[j]:
            return True
    return False


@njit(cache=True, error_model="numpy", inline="always")
def step_ships(
    u: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    suspended_until: np.ndarray,
    crashes: np.ndarray,
    done: np.ndarray,
    piece: np.ndarray,
    next_bound: np.ndarray,
    drift: np.ndarray,
    piece_zone: np.ndarray,
    next_probe: np.ndarray,
    next_probe_y: np.ndarray,
    zone: np.ndarray,
    walls: tuple,
    obstacles: tuple,
    variant: np.ndarray,
    noise: tuple,
    noise_row: np.ndarray,
    tables: tuple,
    probe_y_inf: np.ndarray,
    const: np.ndarray,
    time_up: bool,
    out_f: np.ndarray,
    out_i: np.ndarray,
    out_b: np.ndarray,
) -> bool:
    """One tick of every ship (the reference: ``Engine._step_numpy``); False on a bad input.

    The state arrays from ``suspended_until`` to ``zone`` are updated in place (``x`` and
    ``y`` are read only: a step's positions are new arrays, as in the reference); the new
    positions and everything a :class:`~soclab.levels.observation.StepResult` reports go
    to the rows of ``out_f``, ``out_i`` and ``out_b``. Ship i plays variant ``variant[i]``,
    whose deterministic input-noise segments are ``noise`` (y, factor, edges) from
    ``edges[v]`` to ``edges[v + 1]`` (levels/variants.py); ``noise_row`` is this tick's row
    of stochastic input-noise factors (empty without them).
    """
    n = x.size
    for i in range(n):
        if u[i] < -1 or u[i] > 1:
            return False
    lys, lxs, rys, rxs = walls
    ox, oy, orad, candidates = obstacles
    flat_bounds, flat_values, flat_zones, width = tables
    noise_y, noise_m, noise_edges = noise
    steer_speed, dt, d_y = const[C_STEER], const[C_DT], const[C_DY]
    half_w, half_h = const[C_HALF_W], const[C_HALF_H]
    has_noise_t = noise_row.size > 0
    n_probes = probe_y_inf.size - 1
    for i in range(n):
        active = not done[i]
        ui = u[i] if active else 0
        di = drift[i] if active else 0.0
        steer = ui * steer_speed
        lo, hi = noise_edges[variant[i]], noise_edges[variant[i] + 1]
        if lo < hi:
            k = search_right_in(noise_y, lo, hi, y[i]) - 1
            steer = steer * (noise_m[k] if k >= lo else 1.0)
        if has_noise_t:
            steer = steer * noise_row[i]
        xi = x[i] + (steer + di) * dt
        yi = y[i] + d_y if active else y[i]
        suspended = yi < suspended_until[i]
        crashed = False
        if active and not suspended:
            crashed = hull_hits(
                xi, yi, half_w, half_h, lys, lxs, rys, rxs, ox, oy, orad, const[C_REACH], candidates
            )
        if crashed:
            xi = 0.5 * (wall_x(yi, lys, lxs) + wall_x(yi, rys, rxs))
            suspended_until[i] = yi + const[C_SUSPEND]
            crashes[i] += 1
            suspended = True
        probe = -1
        if n_probes and active and yi >= next_probe_y[i]:
            probe = next_probe[i]
            next_probe[i] += 1
            next_probe_y[i] = probe_y_inf[next_probe[i]]
        # the piece of the drift table that holds the new y
        if yi >= next_bound[i]:
            base = i * width
            p = piece[i]
            while yi >= flat_bounds[base + p + 1]:
                p += 1
            piece[i] = p
            next_bound[i] = flat_bounds[base + p + 1]
            drift[i] = flat_values[base + p]
            piece_zone[i] = flat_zones[base + p]
        changed = active and piece_zone[i] != zone[i]
        zone[i] = piece_zone[i]
        terminated = active and yi >= const[C_LENGTH]
        truncated = active and time_up and not terminated
        if terminated or truncated:
            done[i] = True
        out_f[F_X, i], out_f[F_Y, i], out_f[F_DRIFT, i] = xi, yi, di
        out_i[I_INPUT, i], out_i[I_PROBE, i], out_i[I_ZONE, i] = ui, probe, zone[i]
        out_b[B_CRASH, i], out_b[B_SUSPENDED, i] = crashed, suspended
        out_b[B_ZONE_CHANGED, i] = changed
        out_b[B_TERMINATED, i], out_b[B_TRUNCATED, i] = terminated, truncated
    return True


@njit(cache=True, error_model="numpy")
def observe_ships(
    x: np.ndarray,
    y: np.ndarray,
    suspended_until: np.ndarray,
    rows_dy: np.ndarray,
    walls: tuple,
    variant: np.ndarray,
    markers: tuple,
    vis: tuple,
    view_above: float,
    fov: float,
    wall_left: np.ndarray,
    wall_right: np.ndarray,
    marker: np.ndarray,
    obstacles: np.ndarray,
    mask: np.ndarray,
    ids: np.ndarray,
    suspended: np.ndarray,
) -> None:
    """What each ship sees (the reference: ``Engine._observe_numpy``), into the given arrays.

    Ship i sees the markers of variant ``v = variant[i]``: ``markers`` (bounds, codes,
    edges) hold every variant's step table of levels/variants.py ``marker_table``, its
    bounds from ``edges[v]`` to ``edges[v + 1]`` and its codes from ``edges[v] + v`` on.
    ``obstacles``, ``mask`` and ``ids`` come as (0, False, -1) for a level without obstacles.
    """
    lys, lxs, rys, rxs = walls
    mk_bounds, mk_codes, mk_edges = markers
    vx, vy, vr, order, r_max = vis
    n_rows = rows_dy.size
    n_vis = vy.size
    m = mask.shape[1]
    for i in range(x.size):
        xi, yi = x[i], y[i]
        b0, b1 = mk_edges[variant[i]], mk_edges[variant[i] + 1]
        c0 = b0 + variant[i]  # the code below the variant's first bound
        # the rows go up in y: each look-up walks on from the previous row's
        ry = yi + rows_dy[0]
        jl, jr = search_right(lys, ry) - 1, search_right(rys, ry) - 1
        jm = search_right_in(mk_bounds, b0, b1, ry)
        for r in range(n_rows):
            ry = yi + rows_dy[r]
            jl, jr = wall_walk(ry, lys, jl), wall_walk(ry, rys, jr)
            wall_left[i, r] = wall_x_seg(ry, lys, lxs, jl) - xi
            wall_right[i, r] = wall_x_seg(ry, rys, rxs, jr) - xi
            while jm < b1 and mk_bounds[jm] <= ry:
                jm += 1
            marker[i, r] = mk_codes[c0 + jm - b0]
        suspended[i] = yi < suspended_until[i]
        if n_vis == 0:
            continue
        top = yi - view_above
        bottom = yi + fov
        i0 = search_left(vy, top - r_max)
        for k in range(m):
            j = i0 + k
            ok = j < n_vis
            if ok:
                ok = vy[j] + vr[j] >= top and vy[j] - vr[j] <= bottom
            if ok:
                obstacles[i, k, 0] = vx[j] - xi
                obstacles[i, k, 1] = vy[j] - yi
                obstacles[i, k, 2] = vr[j]
                mask[i, k] = True
                ids[i, k] = order[j]
            else:
                obstacles[i, k, 0] = 0.0
                obstacles[i, k, 1] = 0.0
                obstacles[i, k, 2] = 0.0
                mask[i, k] = False
                ids[i, k] = -1
