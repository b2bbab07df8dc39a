"""Steps, directions and held runs: the core of the strategy-change measure.

:mod:`analysis.measures` defines the measure (what counts, paper §4.1) and its public
functions; this module cuts the per-tick input into simulation steps, gives each step
its direction and finds the onsets of held runs, vectorised over ``(N, ticks)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from soclab.common.errors import BadInput


def as_inputs(inputs: Any) -> np.ndarray:
    """``inputs`` as a 2-D int8 array, checked to hold only −1, 0 and +1."""
    arr = np.asarray(inputs)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise BadInput(f"steering input: expected shape (ticks,) or (N, ticks), got {arr.shape}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise BadInput("steering input: contains NaN or infinite values")
    if arr.dtype.kind not in "biuf":
        raise BadInput(f"steering input: expected numbers -1/0/+1, got dtype {arr.dtype}")
    if arr.dtype == np.bool_:
        return arr.astype(np.int8)
    if arr.size:
        ok = (arr.min() >= -1) and (arr.max() <= 1)
        if ok and arr.dtype.kind == "f":
            ok = bool(np.all(arr == np.round(arr)))
        if not ok:
            bad = arr[~np.isin(arr, (-1, 0, 1))].flat[0]
            raise BadInput(f"steering input: values must be -1, 0 or +1, got {bad!r}")
    return arr.astype(np.int8, copy=False)


def _check_step(dt: float, step_s: float) -> None:
    if not (dt > 0 and step_s > 0 and np.isfinite(dt) and np.isfinite(step_s)):
        raise BadInput(f"strategy changes: dt and step_s must be positive, got {dt!r}, {step_s!r}")
    if step_s < 0.002:
        raise BadInput(f"strategy changes: step_s {step_s!r} s is below 2 ms")


def _step_starts(n_ticks: int, dt: float, step_s: float) -> np.ndarray:
    """First tick of every step of at least one tick: tick i is in step floor(i·dt/step_s)."""
    step_of = np.floor(np.arange(n_ticks) * (dt / step_s) + 1e-9).astype(np.int64)
    return np.flatnonzero(np.diff(step_of, prepend=-1))


def _sub_tick_steps(
    x: np.ndarray, dt: float, step_s: float, significance: float, lengths: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Steps shorter than a tick: step j holds the input of the tick its start falls in."""
    t = x.shape[1]
    n_steps = int(np.ceil(t * dt / step_s - 1e-9))
    tick_of = np.minimum(
        np.floor(np.arange(n_steps) * (step_s / dt) + 1e-9).astype(np.int64), t - 1
    )
    u = x[:, tick_of]
    played = np.ones(u.shape, dtype=bool)
    if lengths is not None:
        played = tick_of[None, :] < lengths[:, None]
    directional = (np.abs(u) >= significance - 1e-9) & played
    return np.where(directional, np.sign(u), 0).astype(np.int8), tick_of


def step_directions(
    inputs: Any,
    dt: float,
    step_s: float,
    significance: float,
    lengths: Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Each step's dominant direction: ``(directions (N, S) int8, tick each step starts in (S,))``.

    A step is directional (±1) if the mean input over its ticks has magnitude
    ≥ ``significance``, else 0. ``lengths`` (per run) marks ticks at and after
    ``lengths[n]`` as not played: a step averages only played ticks, and a step with
    none is 0 — so a run padded into a batch scores exactly as it does alone. A step
    shorter than a tick (``step_s < dt``, e.g. the default
    :data:`analysis.measures.STEP_S`) takes the input of the tick it starts in.
    """
    x = as_inputs(inputs)
    n, t = x.shape
    _check_step(dt, step_s)
    if not 0 < significance <= 1:
        raise BadInput(f"strategy changes: significance must be in (0, 1], got {significance!r}")
    ln = None
    if lengths is not None:
        ln = np.asarray(lengths, dtype=np.int64).reshape(-1)
        if ln.shape[0] != n:
            raise BadInput(f"strategy changes: {ln.shape[0]} lengths for {n} runs")
    if t == 0:
        return np.zeros((n, 0), dtype=np.int8), np.zeros(0, dtype=np.int64)
    if step_s < dt * (1 - 1e-9):
        return _sub_tick_steps(x, dt, step_s, significance, ln)
    starts = _step_starts(t, dt, step_s)
    ends = np.append(starts[1:], t)
    if ln is not None:
        x = np.where(np.arange(t)[None, :] < ln[:, None], x, 0).astype(np.int8)
        counts = np.clip(ln[:, None] - starts[None, :], 0, (ends - starts)[None, :])
    else:
        counts = (ends - starts)[None, :]
    width = ends - starts
    r = int(width[0])
    if np.all(width[:-1] == r):
        # equal steps (the usual 3 ticks): a sum of r strided slices, much faster than reduceat
        padded = np.zeros((n, starts.size * r), dtype=np.int16)
        padded[:, :t] = x
        sums = padded[:, 0::r].copy()
        for j in range(1, r):
            sums += padded[:, j::r]
    else:
        sums = np.add.reduceat(x.astype(np.int16), starts, axis=1)
    # |sum| >= significance * count, in integers where possible (tolerance for 2/3 etc.)
    directional = (np.abs(sums) >= significance * counts - 1e-9) & (counts > 0)
    return np.where(directional, np.sign(sums), 0).astype(np.int8), starts


def change_mask_from_directions(d: np.ndarray, min_hold: int, count_first: bool) -> np.ndarray:
    """Onsets of held runs that differ from the previous held run (analysis.measures).

    ``d`` are step directions (N, S); a held run is >= ``min_hold`` steps of one
    non-zero direction; the first held run of a row is an onset only if ``count_first``.
    """
    n, s = d.shape
    out = np.zeros((n, s), dtype=bool)
    if s < min_hold:
        return out
    prev = np.concatenate([np.zeros((n, 1), dtype=d.dtype), d[:, :-1]], axis=1)
    run_start = (d != 0) & (d != prev)
    w = s - min_hold + 1
    held = np.ones((n, w), dtype=bool)
    for j in range(1, min_hold):
        held &= d[:, j : j + w] == d[:, :w]
    held_start = np.zeros((n, s), dtype=bool)
    held_start[:, :w] = run_start[:, :w] & held
    # compare each held run with the previous held run of the same row (sparse: few per row)
    rows, cols = np.nonzero(held_start)
    dirs = d[rows, cols]
    first = np.ones(rows.size, dtype=bool)
    first[1:] = rows[1:] != rows[:-1]
    differs = np.ones(rows.size, dtype=bool)
    differs[1:] = dirs[1:] != dirs[:-1]
    keep = np.where(first, count_first, differs)
    out[rows[keep], cols[keep]] = True
    return out


def frame_inputs(frames: pd.DataFrame, dt: float) -> tuple[np.ndarray, float]:
    """One run's input per tick from a frames table, and the time of its first tick."""
    if "input" not in frames.columns:
        raise BadInput("strategy changes: the frames table has no 'input' column")
    if "run_id" in frames.columns and frames["run_id"].nunique() > 1:
        raise BadInput("strategy changes: the frames hold several runs; use measures_by_run")
    if len(frames) == 0:
        return np.zeros(0, dtype=np.int8), 0.0
    if "tick" in frames.columns:
        tick = frames["tick"].to_numpy(dtype=np.int64)
        order = np.argsort(tick, kind="stable")
        tick = tick[order]
        if np.any(np.diff(tick) <= 0):
            raise BadInput("strategy changes: the frames repeat a tick")
        u = np.zeros(int(tick[-1] - tick[0]) + 1, dtype=np.int8)
        u[tick - tick[0]] = as_inputs(frames["input"].to_numpy()[order])[0]
    else:
        order = np.arange(len(frames))
        u = as_inputs(frames["input"].to_numpy())[0]
    t0 = float(frames["t"].to_numpy()[order[0]]) if "t" in frames.columns else 0.0
    return u, t0
