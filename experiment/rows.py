"""A tick of the run loop as database rows: frame rows, model-frame rows and probe records.

The one conversion from what :class:`model.run_loop.LevelRun` produces to what the
recorder stores, used by the participant app (row by row, as it plays), by model
results (whole runs at once, :mod:`experiment.model_recording`) and by replay.
The columns are read off the schema (:mod:`data.columns`): the step result's fields
carry the frame table's column names, and the model's internals carry the
model-frame table's, so a column added to the schema needs no edit here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from soclab.common.clock import DT
from soclab.data.columns import FRAME_DATA_COLUMNS, FRAME_DTYPES, MODEL_DATA_COLUMNS
from soclab.levels.engine import StepResult
from soclab.model.memory import STRATEGY_NAMES

#: The question of a momentary probe and of one about the whole trial (docs/design.md §5).
QUESTION = "How much control did you feel over the spaceship just now?"
LEVEL_QUESTION = "How much control did you feel over the spaceship in this level?"
#: Model-frame columns but ``tick`` (the internals of a tick).
INTERNAL_COLUMNS: tuple[str, ...] = MODEL_DATA_COLUMNS[1:]


def frame_row(res: StepResult, i: int = 0) -> dict[str, Any]:
    """Run ``i``'s frame of one step, by frame column (plain Python scalars)."""
    row: dict[str, Any] = {"tick": int(res.tick), "t": float(res.t)}
    for name in FRAME_DATA_COLUMNS[2:]:
        row[name] = getattr(res, name)[i].item()
    return row


def frame_columns(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Frame rows (:func:`frame_row`) as columns in their canonical dtypes."""
    return {
        name: np.asarray([r[name] for r in rows], dtype=FRAME_DTYPES[name])
        for name in FRAME_DATA_COLUMNS
    }


def stacked_frame_columns(frames: Mapping[str, np.ndarray], n: int, i: int) -> dict[str, Any]:
    """Run ``i``'s first ``n`` frames of a simulation's stacked step fields, by frame column.

    ``frames`` holds (T, N) arrays of the step-result fields but ``tick`` and ``t``
    (:data:`model.simulation.FRAME_KEYS`); the run's ticks are 1..n.
    """
    ticks = np.arange(1, n + 1)
    cols: dict[str, Any] = {"tick": ticks, "t": ticks * DT}
    for name in FRAME_DATA_COLUMNS[2:]:
        cols[name] = frames[name][:n, i]
    return cols


def strategy_names(codes: Any) -> Any:
    """Strategy codes as names (None for -1, no strategy); a scalar or a sequence."""
    if np.ndim(codes) == 0:
        c = int(codes)
        return None if c < 0 else STRATEGY_NAMES[c]
    return [None if c < 0 else STRATEGY_NAMES[int(c)] for c in codes]


def model_frame_row(internals: Mapping[str, np.ndarray], i: int = 0) -> dict[str, Any]:
    """Agent ``i``'s internals of one tick (``SoCAgent.internals()``) by model-frame column."""
    row = {n: internals[n][i].item() for n in INTERNAL_COLUMNS if n != "strategy"}
    row["strategy"] = strategy_names(internals["strategy"][i])
    return row


def model_frame_columns(traces: Mapping[str, Any]) -> dict[str, Any]:
    """One agent's per-tick traces by model-frame column (strategy codes as names)."""
    out = {n: traces[n] for n in INTERNAL_COLUMNS if n != "strategy"}
    out["strategy"] = strategy_names(traces["strategy"])
    return out


def probe_record(answer: Mapping[str, Any]) -> dict[str, Any]:
    """A model's probe answer (:func:`model.run_loop.answer_probes`) as a probe record.

    The keys are :meth:`Recorder.record_probe`'s; the question is the one the app
    shows for the probe's scope.
    """
    return {
        "tick": int(answer["tick"]),
        "probe": str(answer["name"]),
        "question": LEVEL_QUESTION if answer["scope"] == "trial" else QUESTION,
        "scale": str(answer["scale"]),
        "rating": float(answer["rating"]),
        "respondent": "model",
        "ll_soc": answer["ll_soc"],
        "hl_soc": answer["hl_soc"],
    }
