"""The behavioural measures of docs/design.md §5, one function each, for humans and models alike.

Every measure works on plain numpy arrays, so that the same code scores a
participant's recorded frames, a model run and 10⁵ simulated runs of a fit:

* :func:`crashes` — crashes per run;
* the strategy-change measure (paper §4.1) — :func:`strategy_changes` and its batched
  forms, defined in :mod:`analysis.strategy_changes` (what counts, the step length
  and the first held run are explained there);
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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

# The strategy-change measure is one of the measures of design §5; its functions are
# part of this module's interface.
from soclab.analysis.strategy_changes import (
    COMPAS_STEP_S,
    DT,
    MIN_HOLD,
    SIGNIFICANCE,
    STEP_S,
    count_strategy_changes,
    step_directions,
    strategy_change_mask,
    strategy_changes,
    strategy_changes_batch,
)
from soclab.common.errors import BadInput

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


# The measures of recorded runs and the drift response have their own modules (they read
# DataFrames and positions, not input arrays); one import path for all.
from soclab.analysis.drift_response import (  # noqa: E402
    DRIFT_WINDOW_S,
    drift_response,
    drift_response_frames,
)
from soclab.analysis.measures_runs import measures_by_run, run_measures  # noqa: E402

__all__ = [
    "AFTER_S",
    "BEFORE_S",
    "COMPAS_STEP_S",
    "DRIFT_WINDOW_S",
    "DT",
    "MIN_HOLD",
    "SIGNIFICANCE",
    "STEP_S",
    "count_strategy_changes",
    "crashes",
    "drift_response",
    "drift_response_frames",
    "mean_soc_around_changes",
    "measures_by_run",
    "monitor_selection_ticks",
    "run_measures",
    "soc_around_changes",
    "soc_around_monitor_selections",
    "step_directions",
    "strategy_change_mask",
    "strategy_changes",
    "strategy_changes_batch",
]
