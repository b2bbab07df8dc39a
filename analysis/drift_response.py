"""The drift response: how far a drift carries the ship before compensation takes hold.

One of the shared measures (docs/design.md §5), for humans and models alike, from the
ship's x and y per tick: the peak lateral excursion |x − x at entry| in the first
:data:`DRIFT_WINDOW_S` after the ship enters each drift zone. It is the fit's optional
statistic about K (what it measures: docs/recovery/fit-statistics.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from soclab.common.clock import DT
from soclab.common.errors import BadInput

#: Window after a drift zone's onset over which :func:`drift_response` takes the peak (s).
DRIFT_WINDOW_S = 0.75


def drift_response(
    x: Any,
    y: Any,
    level: Any,
    window_s: float = DRIFT_WINDOW_S,
    *,
    crashed: Any = None,
    lengths: Sequence[int] | np.ndarray | None = None,
    dt: float = DT,
) -> np.ndarray:
    """Peak lateral excursion after the onset of each drift zone: ``(N, Z)`` float, px.

    ``x``, ``y``: the ship's position per tick, ``(N, ticks)`` (or ``(ticks,)``), as
    recorded for humans and models alike; ``level``: the :class:`levels.level.Level`
    played (its ``drift`` zones, in y order, give the Z columns).

    For zone z and run n, the entry tick e is the first tick with ``y >= z.y0``; the
    reference is x at the tick before (the position when the drift set in; x at tick
    0 if e = 0). The value is ``max |x[t] − x_ref|`` over the ``round(window_s/dt)``
    ticks from e on: how far the drift carries the ship before compensation takes
    hold (the drift pushes ``strength·dt`` px per tick until the steering answers it).
    Ticks at or after ``lengths[n]`` (not played) and from the first crash in the
    window on (``crashed`` flags, the ship is put back to the corridor middle) are
    left out. NaN where the zone is never entered or no tick of the window is usable.

    Why this window: on the paper levels the ship enters every zone at the same x in
    every seed, so the peak in the first 0.75 s is the reaction to the drift itself;
    later the obstacle and the CCL's strategies move the ship, and those movements
    do not depend on K (measured, see :mod:`analysis.fit`).
    """
    xx = np.asarray(x, dtype=float)
    yy = np.asarray(y, dtype=float)
    if xx.ndim == 1:
        xx, yy = xx[None, :], yy[None, :]
    if xx.ndim != 2 or xx.shape != yy.shape:
        raise BadInput(
            f"drift_response: x and y must have one shape (N, ticks), got {xx.shape}, {yy.shape}"
        )
    if not (window_s > 0 and dt > 0 and np.isfinite(window_s) and np.isfinite(dt)):
        raise BadInput(
            f"drift_response: window_s and dt must be positive, got {window_s!r}, {dt!r}"
        )
    n, t = xx.shape
    zones = list(level.drift)
    out = np.full((n, len(zones)), np.nan)
    if t == 0 or not zones:
        return out
    ln = np.full(n, t, dtype=np.int64) if lengths is None else np.asarray(lengths, dtype=np.int64)
    if ln.shape != (n,):
        raise BadInput(f"drift_response: {ln.size} lengths for {n} runs")
    played = np.arange(t)[None, :] < np.minimum(ln, t)[:, None]
    cr = None
    if crashed is not None:
        cr = np.asarray(crashed).astype(bool).reshape(n, t)
    w = max(1, int(round(window_s / dt)))
    rows = np.arange(n)[:, None]
    offs = np.arange(w)[None, :]
    for j, z in enumerate(zones):
        inside = (yy >= z.y0) & played
        entered = inside.any(axis=1)
        e = np.argmax(inside, axis=1)
        ref = xx[np.arange(n), np.maximum(e - 1, 0)]
        idx = e[:, None] + offs
        ok = (idx < t) & entered[:, None]
        idx = np.minimum(idx, t - 1)
        ok &= played[rows, idx]
        if cr is not None:  # drop the crash tick and everything after it in the window
            ok &= np.cumsum(cr[rows, idx] & ok, axis=1) == 0
        dev = np.where(ok, np.abs(xx[rows, idx] - ref[:, None]), -np.inf)
        peak = dev.max(axis=1)
        out[:, j] = np.where(ok.any(axis=1), peak, np.nan)
    return out


def drift_response_frames(
    frames: pd.DataFrame, level: Any, window_s: float = DRIFT_WINDOW_S
) -> np.ndarray:
    """:func:`drift_response` of one run's frames table (``x``, ``y``, optional ``crash``): ``(Z,)``."""
    for col in ("x", "y"):
        if col not in frames.columns:
            raise BadInput(f"drift_response: the frames table has no {col!r} column")
    if "run_id" in frames.columns and frames["run_id"].nunique() > 1:
        raise BadInput("drift_response: the frames hold several runs; pass one run")
    fr = frames.sort_values("tick") if "tick" in frames.columns else frames
    crashed = fr["crash"].to_numpy(dtype=bool) if "crash" in fr.columns else None
    return drift_response(
        fr["x"].to_numpy(dtype=float),
        fr["y"].to_numpy(dtype=float),
        level,
        window_s,
        crashed=None if crashed is None else crashed[None, :],
    )[0]
