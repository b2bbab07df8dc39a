"""The behavioural measures of docs/design.md §5, one function each, for humans and models alike.

Every measure works on plain numpy arrays, so that the same code scores a
participant's recorded frames, a model run and 10⁵ simulated runs of a fit:

* :func:`crashes` — crashes per run;
* :func:`strategy_changes` — onset times of strategy changes in one run's steering
  input; :func:`count_strategy_changes` / :func:`strategy_change_mask` are the
  vectorised forms over an ``(N, ticks)`` array (the single-run function calls the
  batched one, so there is exactly one definition);
* :func:`soc_around_changes` — mean SoC over [t − 150 ms, t) and [t, t + 600 ms] of
  each change;
* :func:`run_measures` / :func:`measures_by_run` — all of them for runs read from the
  database (``data.read.frames`` / ``data.read.model_frames`` DataFrames);
* :func:`drift_response` — the peak lateral excursion of the ship in the first
  :data:`DRIFT_WINDOW_S` after it enters each drift zone, from x and y per tick
  (vectorised over ``(N, ticks)``); :func:`drift_response_frames` for one recorded run.
  It is not part of :func:`run_measures` (whose results stay as they were); it lives in
  :mod:`analysis.drift_response` (and the DataFrame helpers in :mod:`analysis.measures_runs`).

Array convention: batched arrays are ``(N, ticks)`` — one row per run, one column per
60 Hz tick, in the order the ticks were played. (``model.simulation.simulate`` traces are
``(ticks, N)``: pass ``traces["input"].T``.)

**What counts as a strategy change** (paper §4.1: "a significant directional change
that is then kept for at least 6 simulation steps"; the paper's simulation step is
the 50 ms ACT-R cycle):

1. The input u ∈ {−1, 0, +1} per tick is cut into steps of ``step_s`` (50 ms = 3
   ticks at 60 Hz; tick i belongs to step ⌊i·dt/step_s⌋). A step's value is the mean
   input over the ticks it holds (a last, partial step averages the ticks it has).
2. A step is *directional* if |mean| ≥ ``significance`` (default 0.5: at least 2 of 3
   ticks pressed the same way, net); its direction is the sign, otherwise 0. So
   jitter (alternating keys) and light pulsing (e.g. 1 tick in 3, as when a weak
   drift is compensated) are direction 0.
3. A *held run* is a maximal run of consecutive steps with the same non-zero
   direction that lasts ≥ ``min_hold`` steps (6 steps = 300 ms). Shorter runs, and
   pauses (direction 0), are ignored: they neither count nor reset anything.
4. A strategy change is the onset (first step) of a held run whose direction differs
   from the previous held run's. Runs of the same direction separated by a pause or
   by a short opposite burst are one strategy.
5. **The first held run of a run counts** (``count_first=True``): every level starts
   with a straight lead-in, so the first sustained steering is a change from
   "straight ahead" (direction 0) to a direction — the adoption of a strategy such as
   passing an obstacle on its left. With ``count_first=False`` only reversals count.

The onset time of a change is the time of the first tick of its onset step,
``t0 + i·dt``, on the same clock as the run's frames when ``t0`` is the time of the
run's first tick (the DataFrame helpers do this).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from soclab.common.clock import DT
from soclab.common.errors import BadInput

#: The paper's simulation step (one ACT-R cycle).
STEP_S = 0.05
#: Steps a new direction must be kept to count as a strategy change.
MIN_HOLD = 6
#: |mean input| over a step at which the step counts as directional.
SIGNIFICANCE = 0.5
#: SoC windows around a change (paper §4.1: prior 150 ms, posterior 600 ms).
BEFORE_S = 0.15
AFTER_S = 0.6
#: Rows per chunk in the batched detector (bounds memory for 10⁵-run batches).
CHUNK_ROWS = 8192


# ----------------------------------------------------------------------- crashes
def crashes(frames: Any) -> Any:
    """Crashes per run: the number of ticks whose crash flag is set.

    ``frames`` is one of
    * a frames DataFrame (``data.read.frames``) with a ``crash`` column: an ``int``
      for one run, or a ``pandas.Series`` indexed by ``run_id`` when it holds several;
    * a 1-D array of per-tick crash flags (bool or 0/1): an ``int``;
    * a 2-D ``(N, ticks)`` array: an ``(N,)`` int64 array.

    The engine flags a crash on the one tick the hull hits (the ship is then put back
    and collisions are suspended), so the count of flagged ticks is the crash count.
    """
    if isinstance(frames, pd.DataFrame):
        if "crash" not in frames.columns:
            raise BadInput("crashes: the frames table has no 'crash' column")
        flags = frames["crash"].astype(bool)
        if "run_id" in frames.columns and frames["run_id"].nunique() > 1:
            return flags.groupby(frames["run_id"]).sum().astype("int64")
        return int(flags.sum())
    arr = np.asarray(frames)
    if arr.ndim == 1:
        return int(np.count_nonzero(arr))
    if arr.ndim == 2:
        return np.count_nonzero(arr, axis=1).astype(np.int64)
    raise BadInput(
        f"crashes: expected per-tick flags of shape (ticks,) or (N, ticks), got {arr.shape}"
    )


# ------------------------------------------------------------- strategy changes
def _as_inputs(inputs: Any) -> np.ndarray:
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


def _step_starts(n_ticks: int, dt: float, step_s: float) -> np.ndarray:
    """First tick of every step: tick i is in step floor(i·dt/step_s)."""
    if not (dt > 0 and step_s > 0 and np.isfinite(dt) and np.isfinite(step_s)):
        raise BadInput(f"strategy changes: dt and step_s must be positive, got {dt!r}, {step_s!r}")
    if step_s < dt * (1 - 1e-9):
        raise BadInput(f"strategy changes: step_s {step_s!r} is shorter than one tick ({dt!r} s)")
    step_of = np.floor(np.arange(n_ticks) * (dt / step_s) + 1e-9).astype(np.int64)
    return np.flatnonzero(np.diff(step_of, prepend=-1))


def step_directions(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    significance: float = SIGNIFICANCE,
    lengths: Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Each step's dominant direction: ``(directions (N, S) int8, first tick of each step (S,))``.

    A step is directional (±1) if the mean input over its ticks has magnitude
    ≥ ``significance``, else 0. ``lengths`` (per run) marks ticks at and after
    ``lengths[n]`` as not played: a step averages only played ticks, and a step with
    none is 0 — so a run padded into a batch scores exactly as it does alone.
    """
    x = _as_inputs(inputs)
    n, t = x.shape
    if not 0 < significance <= 1:
        raise BadInput(f"strategy changes: significance must be in (0, 1], got {significance!r}")
    if t == 0:
        return np.zeros((n, 0), dtype=np.int8), np.zeros(0, dtype=np.int64)
    starts = _step_starts(t, dt, step_s)
    ends = np.append(starts[1:], t)
    if lengths is not None:
        ln = np.asarray(lengths, dtype=np.int64).reshape(-1)
        if ln.shape[0] != n:
            raise BadInput(f"strategy changes: {ln.shape[0]} lengths for {n} runs")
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


def _change_mask_from_directions(d: np.ndarray, min_hold: int, count_first: bool) -> np.ndarray:
    """Onsets of held runs that differ from the previous held run (see module docstring)."""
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


def strategy_change_mask(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    min_hold: int = MIN_HOLD,
    significance: float = SIGNIFICANCE,
    *,
    count_first: bool = True,
    lengths: Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised detector: ``(onset mask (N, S) bool, first tick of each step (S,))``.

    ``mask[n, s]`` is True where a strategy change of run n begins at step s, as
    defined in the module docstring. ``inputs`` is ``(N, ticks)`` (or ``(ticks,)``).
    """
    if isinstance(min_hold, bool) or not isinstance(min_hold, int | np.integer) or min_hold < 1:
        raise BadInput(f"strategy changes: min_hold must be a whole number >= 1, got {min_hold!r}")
    d, starts = step_directions(inputs, dt, step_s, significance, lengths)
    return _change_mask_from_directions(d, int(min_hold), count_first), starts


def count_strategy_changes(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    min_hold: int = MIN_HOLD,
    significance: float = SIGNIFICANCE,
    *,
    count_first: bool = True,
    lengths: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """Strategy changes per run of an ``(N, ticks)`` input array: ``(N,)`` int64.

    Works in chunks of :data:`CHUNK_ROWS` rows, so 10⁵ runs of 25 s need ~60 MB.
    """
    x = _as_inputs(inputs)
    ln = None if lengths is None else np.asarray(lengths, dtype=np.int64).reshape(-1)
    if ln is not None and ln.shape[0] != x.shape[0]:
        raise BadInput(f"strategy changes: {ln.shape[0]} lengths for {x.shape[0]} runs")
    out = np.zeros(x.shape[0], dtype=np.int64)
    for a in range(0, x.shape[0], CHUNK_ROWS):
        b = a + CHUNK_ROWS
        mask, _ = strategy_change_mask(
            x[a:b],
            dt,
            step_s,
            min_hold,
            significance,
            count_first=count_first,
            lengths=None if ln is None else ln[a:b],
        )
        out[a:b] = mask.sum(axis=1)
    return out


def strategy_changes_batch(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    min_hold: int = MIN_HOLD,
    significance: float = SIGNIFICANCE,
    *,
    count_first: bool = True,
    lengths: Sequence[int] | np.ndarray | None = None,
    t0: float | Sequence[float] | np.ndarray = 0.0,
) -> list[np.ndarray]:
    """Onset times (s) of the strategy changes of every run of an ``(N, ticks)`` array.

    ``t0`` is the time of each run's first tick (scalar or per run).
    """
    mask, starts = strategy_change_mask(
        inputs, dt, step_s, min_hold, significance, count_first=count_first, lengths=lengths
    )
    t0s = np.broadcast_to(np.asarray(t0, dtype=float), (mask.shape[0],))
    return [t0s[i] + starts[np.flatnonzero(mask[i])] * dt for i in range(mask.shape[0])]


def strategy_changes(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    min_hold: int = MIN_HOLD,
    significance: float = SIGNIFICANCE,
    *,
    count_first: bool = True,
    t0: float = 0.0,
) -> np.ndarray:
    """Onset times (s) of the strategy changes in one run's steering input.

    ``inputs``: the per-tick input (−1/0/+1) as a 1-D array, or one run's frames
    DataFrame (``input`` column; then ticks missing from ``tick`` count as no input
    and the times are on the frames' ``t`` clock). See the module docstring for
    exactly what counts; the first held run counts unless ``count_first=False``.
    """
    if isinstance(inputs, pd.DataFrame):
        u, t0 = _frame_inputs(inputs, dt)
    else:
        u = np.asarray(inputs)
        if u.ndim != 1:
            raise BadInput(
                f"strategy_changes: one run's input must be 1-D, got shape {u.shape}; "
                "use strategy_changes_batch or count_strategy_changes for (N, ticks)"
            )
    return strategy_changes_batch(
        u[None, :], dt, step_s, min_hold, significance, count_first=count_first, t0=t0
    )[0]


def _frame_inputs(frames: pd.DataFrame, dt: float) -> tuple[np.ndarray, float]:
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
        u[tick - tick[0]] = _as_inputs(frames["input"].to_numpy()[order])[0]
    else:
        order = np.arange(len(frames))
        u = _as_inputs(frames["input"].to_numpy())[0]
    t0 = float(frames["t"].to_numpy()[order[0]]) if "t" in frames.columns else 0.0
    return u, t0


# --------------------------------------------------------- SoC around a change
def soc_around_changes(
    t: Any,
    soc: Any,
    change_times: Any,
    before_s: float = BEFORE_S,
    after_s: float = AFTER_S,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean SoC before and after each change: ``(before (C,), after (C,))``.

    *before* is the mean of ``soc`` over samples with t in [tc − before_s, tc), *after*
    over [tc, tc + after_s] (paper §4.1: prior 150 ms, posterior 600 ms). ``t`` must
    increase; NaN SoC samples (e.g. the baseline's HL SoC) are skipped, and a window
    with no usable sample (a change at the very start, or after the end) gives NaN. A
    window cut by the end of the run averages what it has. Times are compared with a
    1e-9 s tolerance, so a change at a sample's time includes that sample in *after*.
    """
    tt = np.asarray(t, dtype=float).reshape(-1)
    ss = np.asarray(soc, dtype=float).reshape(-1)
    tc = np.asarray(change_times, dtype=float).reshape(-1)
    if tt.shape != ss.shape:
        raise BadInput(f"soc_around_changes: t has {tt.size} samples, soc has {ss.size}")
    if tt.size > 1 and np.any(np.diff(tt) <= 0):
        raise BadInput("soc_around_changes: t must increase strictly")
    if not (before_s >= 0 and after_s >= 0):
        raise BadInput(f"soc_around_changes: windows must be >= 0, got {before_s!r}, {after_s!r}")
    finite = np.isfinite(ss)
    csum = np.concatenate([[0.0], np.cumsum(np.where(finite, ss, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(finite)])
    eps = 1e-9

    def window(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        n = ccount[hi] - ccount[lo]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, (csum[hi] - csum[lo]) / np.maximum(n, 1), np.nan)

    b_lo = np.searchsorted(tt, tc - before_s - eps, side="left")
    mid = np.searchsorted(tt, tc - eps, side="left")
    a_hi = np.searchsorted(tt, tc + after_s + eps, side="right")
    return window(b_lo, mid), window(mid, a_hi)


def mean_soc_around_changes(
    t: Any, soc: Any, change_times: Any, before_s: float = BEFORE_S, after_s: float = AFTER_S
) -> tuple[float, float]:
    """Per-run summary: the means over all changes of *before* and *after* (NaN if none)."""
    b, a = soc_around_changes(t, soc, change_times, before_s, after_s)
    return _nanmean(b), _nanmean(a)


def _nanmean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.mean(x[np.isfinite(x)])) if np.isfinite(x).any() else float("nan")


__all__ = [
    "AFTER_S",
    "BEFORE_S",
    "DT",
    "MIN_HOLD",
    "SIGNIFICANCE",
    "STEP_S",
    "count_strategy_changes",
    "crashes",
    "mean_soc_around_changes",
    "soc_around_changes",
    "step_directions",
    "strategy_change_mask",
    "strategy_changes",
    "strategy_changes_batch",
]
