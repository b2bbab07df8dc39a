"""The shared measures of recorded runs: frames (and model frames) read from the database.

:func:`run_measures` applies every measure of :mod:`analysis.measures` to one run's
``data.read.frames`` (and, for a model, ``data.read.model_frames``) DataFrame, and
:func:`measures_by_run` to many; humans and models go through the same code
(docs/design.md §5).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd
from soclab.analysis.measures import (
    DT,
    crashes,
    finite_mean,
    mean_soc_around_changes,
    soc_around_monitor_selections,
    strategy_changes,
)
from soclab.common.errors import BadInput


def run_measures(
    frames: pd.DataFrame,
    model_frames: pd.DataFrame | None = None,
    *,
    dt: float = DT,
    change_kw: Mapping[str, Any] | None = None,
    events: pd.DataFrame | None = None,
) -> dict[str, float | int]:
    """Every measure of one recorded run (human or model).

    ``frames`` is the run's ``data.read.frames`` table; ``model_frames`` (models only)
    its ``data.read.model_frames`` table, whose ``ll_soc`` / ``hl_soc`` are then
    averaged around the changes. Returns crashes, strategy changes, and (with model
    frames) mean LL/HL SoC and LL/HL SoC before/after changes. With the run's
    ``data.read.events`` table as well, also LL/HL SoC before/after the model's own
    monitor-triggered selections (``*_soc_before_monitor`` / ``*_soc_after_monitor``)
    and their number (``monitor_selections``). ``change_kw`` goes to
    :func:`analysis.measures.strategy_changes` (``step_s``, ``min_hold``,
    ``significance``, ``count_first``).
    """
    kw = dict(change_kw or {})
    out: dict[str, float | int] = {"crashes": int(crashes(frames))}
    times = strategy_changes(frames, dt, **kw)
    out["strategy_changes"] = int(times.size)
    if model_frames is not None and len(model_frames):
        mf = model_frames.sort_values("tick")
        if "t" in mf.columns:
            t = mf["t"].to_numpy(dtype=float)
        else:  # model frames carry ticks; put them on the frames' clock
            t0 = float(frames["t"].iloc[0]) - float(frames["tick"].iloc[0]) * dt
            t = t0 + mf["tick"].to_numpy(dtype=float) * dt
        for name in ("ll", "hl"):
            soc = pd.to_numeric(mf[f"{name}_soc"], errors="coerce").to_numpy(dtype=float)
            out[f"mean_{name}_soc"] = finite_mean(soc)
            before, after = mean_soc_around_changes(t, soc, times)
            out[f"{name}_soc_before"] = before
            out[f"{name}_soc_after"] = after
            if events is not None:
                b, a = soc_around_monitor_selections(mf["tick"], soc, events, dt)
                out[f"{name}_soc_before_monitor"] = finite_mean(b)
                out[f"{name}_soc_after_monitor"] = finite_mean(a)
                out["monitor_selections"] = int(b.size)
    return out


def measures_by_run(
    frames: pd.DataFrame,
    model_frames: pd.DataFrame | None = None,
    *,
    dt: float = DT,
    change_kw: Mapping[str, Any] | None = None,
    events: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """:func:`run_measures` for every run of a frames table: one row per ``run_id``."""
    if "run_id" not in frames.columns:
        raise BadInput("measures_by_run: the frames table has no 'run_id' column")
    mf_by = (
        {rid: g for rid, g in model_frames.groupby("run_id")}
        if model_frames is not None and len(model_frames)
        else {}
    )
    ev_by = (
        {rid: g for rid, g in events.groupby("run_id")}
        if events is not None and len(events)
        else {}
    )
    empty = None if events is None else events.iloc[0:0]
    rows = []
    for rid, g in frames.groupby("run_id", sort=True):
        row = {"run_id": int(rid)}
        ev = ev_by.get(rid, empty)
        row.update(run_measures(g, mf_by.get(rid), dt=dt, change_kw=change_kw, events=ev))
        rows.append(row)
    return pd.DataFrame(rows)
