"""What the fit's bank keeps of a simulated run: its counts, drift excursion and probe parts.

The statistics of :mod:`analysis.fit.bank`, computed from a
:func:`model.simulation.simulate` result, for the bank's tasks
(:mod:`analysis.fit.level_group`) and for synthetic participants
(:mod:`analysis.fit.synthetic`) alike; and the level a task names.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

#: Statistics per run, in the order of the last axis of every stats array.
STATS: tuple[str, ...] = ("crashes", "strategy_changes")


def run_stats(inputs: np.ndarray, crashes: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(N, len(STATS)) counts from (N, ticks) inputs: crashes, strategy changes (at the
    measure's step, ``analysis.measures.STEP_S``, which the bank's key records)."""
    from soclab.analysis import measures

    changes = measures.count_strategy_changes(inputs, measures.DT, measures.STEP_S, lengths=lengths)
    return np.stack([np.asarray(crashes, dtype=np.int64), changes], axis=1)


def run_drift(res: Any, level: Any) -> np.ndarray:
    """(N,) drift excursion per run of a :func:`model.simulation.simulate` result (frames recorded).

    The mean over the level's drift zones of :func:`analysis.drift_response.drift_response`
    (every paper level has at most one zone); NaN for a level without drift.
    """
    from soclab.analysis.drift_response import drift_response

    dr = drift_response(
        np.stack(res.frames["x"]).T,
        np.stack(res.frames["y"]).T,
        level,
        crashed=np.stack(res.frames["crash"]).T,
        lengths=res.ticks,
    )
    return zone_mean(dr)


def zone_mean(dr: np.ndarray) -> np.ndarray:
    """(N,) mean over the drift zones of an (N, zones) excursion array; NaN without zones."""
    if dr.shape[1] == 0:
        return np.full(dr.shape[0], np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(dr, axis=1)


def probe_parts(res: Any, level: Any) -> np.ndarray:
    """(N, Q, 2) peak-end parts (worst, final moment) of each run's answer to each of the
    level's Q probes (index = the probe's position in ``level.probes``; NaN: not asked)."""
    out = np.full((len(res.probes), max(len(level.probes), 1), 2), np.nan)
    for i, asked in enumerate(res.probes):
        for p in asked:
            out[i, p["probe"]] = (p["worst"], p["final"])
    return out


def task_level(level_id: str, text: str | None) -> Any:
    """The level of a simulation task: bundled by id, or parsed from its stored TOML text."""
    from soclab.levels.registry import load_level

    if text is None:
        return load_level(level_id)
    import tomllib

    from soclab.levels.format import parse_level

    return parse_level(tomllib.loads(text), f"stored level {level_id}")


def run_record(res: Any, level: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the bank keeps of each run of a :func:`model.simulation.simulate` result
    (frames recorded): (N, len(STATS)) counts, (N,) drift excursions, (N, Q, 2) probe
    parts."""
    return (
        run_stats(res.frames["input"].T, res.crashes, res.ticks),
        run_drift(res, level),
        probe_parts(res, level),
    )
