"""Model results as plain runs for the data layer, and storing them (docs/design.md §6).

:func:`model_runs` turns a :class:`model.simulation.SimulationResult` (which must hold
frames and internals) into :class:`data.model_runs.ModelRun` values with the row
conversions of :mod:`experiment.rows`: engine frames and model internals by schema
column, crash events, the model's own events (its ``probe_judgement`` events
included) and its probe answers. :func:`record_simulation` stores them
through the one persistence path, :func:`data.model_runs.record_model_runs`;
:func:`record_study` stores a study's trials (``soclab simulate --study --db``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from soclab.data.model_runs import ModelRun, ModelSession, record_model_runs
from soclab.data.recorder import Recorder
from soclab.experiment.rows import model_frame_columns, probe_record, stacked_frame_columns
from soclab.levels.level import Level
from soclab.model.params import ModelParams
from soclab.model.simulation import SimulationResult


def participant_code(params: ModelParams) -> str:
    """A pseudonymous code per model variant, e.g. ``model-full-k50-t30`` or ``model-baseline``."""
    if not params.uses_ccl:
        return "model-baseline" if params.dynamic_k else f"model-scl-k{round(params.k * 100)}"
    k = "dyn" if params.dynamic_k else f"{round(params.k * 100)}"
    return f"model-full-k{k}-t{round(params.threshold * 100)}"


def model_runs(
    level: Level,
    result: SimulationResult,
    *,
    master_seed: int = 0,
    config: Mapping[str, Any] | None = None,
) -> list[ModelRun]:
    """Every run of ``result`` as a :class:`ModelRun` (one session per parameter set)."""
    return [
        model_run(
            level,
            result,
            i,
            ModelSession(
                participant_code(result.params[i]),
                result.params[i].to_dict(),
                dict(config or {}, level=level.id),
                int(master_seed),
            ),
        )
        for i in range(len(result.seeds))
    ]


def model_run(
    level: Level,
    result: SimulationResult,
    i: int,
    session: ModelSession,
    extra_summary: Mapping[str, Any] | None = None,
) -> ModelRun:
    """Run ``i`` of ``result`` (frames and internals recorded) as a :class:`ModelRun`."""
    if result.frames is None or result.traces is None:
        raise ValueError(
            "storing a simulation needs simulate(..., record_frames=True, record_internals=True)"
        )
    n = int(result.traces["active"][:, i].sum())
    frames = stacked_frame_columns(result.frames, n, i)
    crashes = [
        {
            "kind": "crash",
            "tick": int(t + 1),
            "x": float(frames["x"][t]),
            "y": float(frames["y"][t]),
        }
        for t in np.flatnonzero(frames["crash"])
    ]
    return ModelRun(
        session=session,
        level_id=level.id,
        level_hash=level.content_hash,
        seed=int(result.seeds[i]),
        frames=frames,
        internals=model_frame_columns({k: v[:n, i] for k, v in result.traces.items()}),
        events=[*crashes, *result.events[i]],
        probes=[probe_record(pr) for pr in result.probes[i]],
        summary=result.summary()[i] | dict(extra_summary or {}),
    )


def record_study(
    recorder: Recorder,
    trial_runs: Sequence[Any],
    params: ModelParams,
    *,
    config: Mapping[str, Any],
    master_seed: int,
    run_meta: Sequence[Mapping[str, Any]],
) -> list[int]:
    """Record a study's trials played by the model as one model session; run ids.

    ``trial_runs``: :class:`model.study_run.TrialRun` in trial order (run order =
    trial index). ``config``: the session config (the study and its trials, and the
    text of each trial's level under ``level_files`` so ``soclab replay`` rebuilds
    it). ``run_meta``: per trial, what its run summary gets besides the model's
    figures (the study, block and conditions, as the app stores them).
    """
    session = ModelSession(participant_code(params), params.to_dict(), dict(config), master_seed)
    runs = [
        model_run(tr.trial.level, tr.result, tr.i, session, meta)
        for tr, meta in zip(trial_runs, run_meta, strict=True)
    ]
    return record_model_runs(recorder, runs)


def record_simulation(
    recorder: Recorder,
    level: Level,
    result: SimulationResult,
    *,
    master_seed: int = 0,
    config: dict[str, Any] | None = None,
) -> list[int]:
    """Record every run of ``result``; runs sharing a parameter set share a session. Run ids."""
    return record_model_runs(
        recorder, model_runs(level, result, master_seed=master_seed, config=config)
    )
