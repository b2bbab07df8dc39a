"""The behavioural measures of docs/design.md §5, one function each, for humans and models alike.

Every measure works on plain numpy arrays, so that the same code scores a
participant's recorded frames, a model run and 10⁵ simulated runs of a fit:

* :func:`crashes` — crashes per run;
* :func:`strategy_changes` — onset times of strategy changes in one run's steering
  input (paper §4.1, below); :func:`count_strategy_changes`,
  :func:`strategy_change_mask` and :func:`strategy_changes_batch` are the vectorised
  forms over an ``(N, ticks)`` array (the single-run function calls the batched one,
  so there is exactly one definition; the steps and held runs are computed in
  :mod:`analysis.strategy_steps`);
* :func:`soc_around_changes` — mean SoC over [t − 150 ms, t) and [t, t + 600 ms] of
  each change (paper §4.1);
* :func:`monitor_selection_ticks` / :func:`soc_around_monitor_selections` — the same
  windows around the model's own strategy selections triggered by action monitoring
  (HL SoC below the CCL threshold, paper §3.4.4), from its ``strategy_selected``
  events;
* :func:`run_measures` / :func:`measures_by_run` — all of them for runs read from the
  database (``data.read.frames`` / ``data.read.model_frames`` DataFrames);
* :func:`drift_response` — the peak lateral excursion of the ship in the first
  :data:`DRIFT_WINDOW_S` after it enters each drift zone (:mod:`analysis.drift_response`).

Array convention: batched arrays are ``(N, ticks)`` — one row per run, one column per
60 Hz tick, in the order the ticks were played. (``model.simulation.simulate`` traces
are ``(ticks, N)``: pass ``traces["input"].T``.)

**What counts as a strategy change** (paper §4.1: "a significant directional change
that is then kept for at least 6 simulation steps"):

1. The input u ∈ {−1, 0, +1} per tick is cut into simulation steps of ``step_s``.
   The paper does not give the step's length. The default, :data:`STEP_S` = 10 ms, is
   the environment step of the authors' code (COMPAS ``actr.py``, ``stepSize = 10``):
   the paper's "simulation steps" are the steps of their simulation. A step shorter
   than a tick samples the tick it starts in (the key held at that moment), so 6 steps
   of 10 ms are 60 ms of one key. The alternative, :data:`ACTR_STEP_S` = 50 ms, is
   one ACT-R cycle and soclab's CCL cycle (3 ticks at 60 Hz; tick i belongs to step
   ⌊i·dt/step_s⌋, a step's value is the mean input over the ticks it holds, a last
   partial step averages the ticks it has); there 6 steps need a key down for about
   0.3 s, longer than any of the model's submovements (at most 0.25 s) and than a
   person's median press. The same default scores people and the model.
2. A step is *directional* if |mean| ≥ ``significance`` (default 0.5: at least 2 of 3
   ticks pressed the same way, net); its direction is the sign, otherwise 0. So
   jitter (alternating keys) and light pulsing (e.g. 1 tick in 3, as when a weak
   drift is compensated) are direction 0 at 50 ms steps; at 10 ms steps each step is
   one tick's key, so its direction is that key's.
3. A *held run* is a maximal run of consecutive steps with the same non-zero
   direction that lasts ≥ ``min_hold`` steps (6). Shorter runs, and pauses
   (direction 0), are ignored: they neither count nor reset anything.
4. A strategy change is the onset (first step) of a held run whose direction differs
   from the previous held run's. Runs of the same direction separated by a pause or
   by a short opposite burst are one strategy.
5. **The first held run of a run is not a change** (``count_first=False``, the
   default): it leaves the straight lead-in every level starts with, so it is the
   first reaction to the first obstacle or drift, not a change of a strategy that was
   being held. ``count_first=True`` counts it too.

The onset time of a change is the time of the tick its onset step starts in,
``t0 + i·dt``, on the same clock as the run's frames when ``t0`` is the time of the
run's first tick (the DataFrame helpers do this).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from soclab.analysis.strategy_steps import (
    as_inputs,
    change_mask_from_directions,
    frame_inputs,
    step_directions,
)
from soclab.common.clock import DT
from soclab.common.errors import BadInput

#: The simulation step, the default for people and the model alike: the environment
#: step of the authors' code (COMPAS ``actr.py``: ``stepSize = 10`` ms), whose
#: "simulation steps" the paper counts (§4.1).
STEP_S = 0.01
#: The alternative step: one ACT-R cycle, soclab's CCL cycle (3 ticks at 60 Hz); 6 of
#: them need a key down for about 0.3 s.
ACTR_STEP_S = 0.05
#: Steps a new direction must be kept to count as a strategy change.
MIN_HOLD = 6
#: |mean input| over a step at which the step counts as directional.
SIGNIFICANCE = 0.5
#: Rows per chunk in the batched detector (bounds memory for 10⁵-run batches).
CHUNK_ROWS = 8192
#: SoC windows around a change (paper §4.1: prior 150 ms, posterior 600 ms).
BEFORE_S = 0.15
AFTER_S = 0.6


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
def strategy_change_mask(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    min_hold: int = MIN_HOLD,
    significance: float = SIGNIFICANCE,
    *,
    count_first: bool = False,
    lengths: Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised detector: ``(onset mask (N, S) bool, first tick of each step (S,))``.

    ``mask[n, s]`` is True where a strategy change of run n begins at step s, as
    defined in the module docstring. ``inputs`` is ``(N, ticks)`` (or ``(ticks,)``).
    """
    if isinstance(min_hold, bool) or not isinstance(min_hold, int | np.integer) or min_hold < 1:
        raise BadInput(f"strategy changes: min_hold must be a whole number >= 1, got {min_hold!r}")
    d, starts = step_directions(inputs, dt, step_s, significance, lengths)
    return change_mask_from_directions(d, int(min_hold), count_first), starts


def count_strategy_changes(
    inputs: Any,
    dt: float = DT,
    step_s: float = STEP_S,
    min_hold: int = MIN_HOLD,
    significance: float = SIGNIFICANCE,
    *,
    count_first: bool = False,
    lengths: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """Strategy changes per run of an ``(N, ticks)`` input array: ``(N,)`` int64.

    Works in chunks of :data:`CHUNK_ROWS` rows, so 10⁵ runs of 25 s need ~60 MB.
    """
    x = as_inputs(inputs)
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
    count_first: bool = False,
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
    count_first: bool = False,
    t0: float = 0.0,
) -> np.ndarray:
    """Onset times (s) of the strategy changes in one run's steering input.

    ``inputs``: the per-tick input (−1/0/+1) as a 1-D array, or one run's frames
    DataFrame (``input`` column; then ticks missing from ``tick`` count as no input
    and the times are on the frames' ``t`` clock). See the module docstring for
    exactly what counts; the first held run counts only with ``count_first=True``.
    """
    if isinstance(inputs, pd.DataFrame):
        u, t0 = frame_inputs(inputs, dt)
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
    return finite_mean(b), finite_mean(a)


def finite_mean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.mean(x[np.isfinite(x)])) if np.isfinite(x).any() else float("nan")


# ------------------------------------ SoC around the model's monitor-triggered selections
#: The ``reason`` of a selection that action monitoring triggered (model/ccl.py).
MONITOR_REASON = "monitor"


def monitor_selection_ticks(events: Any, reasons: Sequence[str] = (MONITOR_REASON,)) -> np.ndarray:
    """Ticks of the model's strategy selections whose reason is one of ``reasons``.

    ``events`` is one run's events: a list of event dicts (``simulate(...).events[i]``:
    ``kind``, ``tick``, ``reason``) or a ``data.read.events`` DataFrame (``kind``,
    ``tick`` and a ``payload`` dict holding ``reason``). Only ``strategy_selected``
    events count; the default reason ``monitor`` means HL SoC had fallen below the
    CCL threshold (paper §3.4.4). Returns the ticks in increasing order (int64).
    """
    if isinstance(events, pd.DataFrame):
        missing = {"kind", "tick"} - set(events.columns)
        if missing:
            raise BadInput(f"monitor selections: the events table has no {sorted(missing)} column")
        if "run_id" in events.columns and events["run_id"].nunique() > 1:
            raise BadInput("monitor selections: the events hold several runs; pass one run's")
        rows = events[events["kind"] == "strategy_selected"]
        if "reason" in rows.columns:
            why = rows["reason"].tolist()
        elif "payload" in rows.columns:
            why = [
                (p or {}).get("reason") if isinstance(p, dict) else None for p in rows["payload"]
            ]
        else:
            raise BadInput("monitor selections: the events table has no 'payload' or 'reason'")
        ticks = [int(t) for t, r in zip(rows["tick"], why, strict=True) if r in reasons]
    else:
        ticks = [
            int(e["tick"])
            for e in events
            if e.get("kind") == "strategy_selected" and e.get("reason") in reasons
        ]
    return np.sort(np.asarray(ticks, dtype=np.int64))


def soc_around_monitor_selections(
    tick: Any,
    soc: Any,
    events: Any,
    dt: float = DT,
    before_s: float = BEFORE_S,
    after_s: float = AFTER_S,
) -> tuple[np.ndarray, np.ndarray]:
    """SoC over [t − 150 ms, t) and [t, t + 600 ms] of each monitor-triggered selection.

    ``tick`` and ``soc`` are one run's per-tick samples (e.g. ``model_frames``'
    ``tick`` and ``ll_soc`` / ``hl_soc``, or ``arange(1, n + 1)`` with a ``simulate``
    trace, whose row i is tick i + 1); ``events`` as for :func:`monitor_selection_ticks`.
    A selection's tick is the tick its goal reached the SCL, so *before* is the SoC
    that triggered it and *after* the SoC under the new strategy. The windows are
    those of :func:`soc_around_changes` (the same function does the averaging).
    """
    tt = np.asarray(tick, dtype=float).reshape(-1) * dt
    sel = monitor_selection_ticks(events).astype(float) * dt
    return soc_around_changes(tt, soc, sel, before_s, after_s)


__all__ = [
    "ACTR_STEP_S",
    "AFTER_S",
    "BEFORE_S",
    "DT",
    "MIN_HOLD",
    "SIGNIFICANCE",
    "STEP_S",
    "count_strategy_changes",
    "crashes",
    "mean_soc_around_changes",
    "monitor_selection_ticks",
    "soc_around_changes",
    "soc_around_monitor_selections",
    "strategy_change_mask",
    "strategy_changes",
    "strategy_changes_batch",
]
