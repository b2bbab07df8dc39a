"""Store simulated model runs through :class:`data.recorder.Recorder` (SPEC §6).

A model run differs from a human run only in the participant kind, the model
parameters on the session and the model_frame rows. One call records one
:class:`model.agent.SimulationResult` (one session per parameter set, one run per
seed): engine frames, model internals, model events, crash events and the
model's probe answers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from soclab.levels.engine import DT
from soclab.levels.format import Level
from soclab.model.agent import SimulationResult
from soclab.model.memory import STRATEGY_NAMES
from soclab.model.params import ModelParams

#: The question a model "answers" at a probe (as shown to participants, SPEC §5).
PROBE_QUESTION = "How much control did you feel over the spaceship just now?"


def participant_code(params: ModelParams) -> str:
    """A pseudonymous code per model variant, e.g. ``model-full-k50-t30`` or ``model-baseline``."""
    if not params.uses_ccl:
        return "model-baseline" if params.dynamic_k else f"model-scl-k{round(params.k * 100)}"
    k = "dyn" if params.dynamic_k else f"{round(params.k * 100)}"
    return f"model-full-k{k}-t{round(params.threshold * 100)}"


def record_model_traces(recorder: Any, run_id: int, ticks: np.ndarray, traces: dict) -> None:
    """One run's per-tick model internals (SPEC §4.5) as model_frame rows.

    ``traces`` holds 1-D arrays of one agent (ll_soc, hl_soc, k, f, pi,
    drift_estimate, goal_x, strategy codes, field_size), aligned with ``ticks``.
    """
    recorder.record_model_frames(
        run_id,
        tick=ticks,
        ll_soc=traces["ll_soc"],
        hl_soc=traces["hl_soc"],
        k=traces["k"],
        f=traces["f"],
        pi=traces["pi"],
        drift_estimate=traces["drift_estimate"],
        goal_x=traces["goal_x"],
        strategy=[None if c < 0 else STRATEGY_NAMES[c] for c in traces["strategy"]],
        field_size=traces["field_size"],
    )


def record_simulation(
    recorder: Any,
    level: Level,
    result: SimulationResult,
    *,
    master_seed: int = 0,
    config: dict[str, Any] | None = None,
) -> list[int]:
    """Record every run of ``result`` (which needs frames and internals); returns run ids.

    Runs that share a parameter set share one session (kind model, mode sim).
    """
    if result.frames is None or result.traces is None:
        raise ValueError(
            "record_simulation needs simulate(..., record_frames=True, record_internals=True)"
        )
    sessions: dict[tuple, int] = {}
    run_ids: list[int] = []
    active = result.traces["active"]
    for i, seed in enumerate(result.seeds):
        p = result.params[i]
        key = (p.variant, p.k, p.threshold)
        if key not in sessions:
            sessions[key] = recorder.start_session(
                participant_code=participant_code(p),
                kind="model",
                mode="sim",
                master_seed=int(master_seed),
                config=dict(config or {}, level=level.id),
                model_params=p.to_dict(),
            )
        sid = sessions[key]
        rid = recorder.start_run(
            sid,
            level_id=level.id,
            level_hash=level.content_hash,
            seed=int(seed),
            order=len(run_ids),
        )
        n = int(active[:, i].sum())
        ticks = np.arange(1, n + 1)
        fr = {k: v[:n, i] for k, v in result.frames.items()}
        recorder.record_frames(
            rid,
            tick=ticks,
            t=ticks * DT,
            x=fr["x"],
            y=fr["y"],
            input=fr["action"],
            drift=fr["drift"],
            crash=fr["crashed"],
            suspended=fr["suspended"],
        )
        record_model_traces(recorder, rid, ticks, {k: v[:n, i] for k, v in result.traces.items()})
        for t in np.flatnonzero(fr["crashed"]):
            recorder.record_event(
                rid,
                int(ticks[t]),
                "crash",
                payload={"x": float(fr["x"][t]), "y": float(fr["y"][t])},
            )
        for ev in result.events[i]:
            payload = {k: v for k, v in ev.items() if k not in ("kind", "tick")}
            recorder.record_event(rid, int(ev["tick"]), ev["kind"], payload=payload)
        for pr in result.probes[i]:
            recorder.record_probe(
                rid,
                tick=int(pr["tick"]),
                probe=pr["name"],
                question=PROBE_QUESTION,
                scale=pr["scale"],
                rating=pr["rating"],
                respondent="model",
                ll_soc=pr["ll_soc"],
                hl_soc=pr["hl_soc"],
            )
        summary = result.summary()[i]
        recorder.end_run(rid, status="completed", summary=summary)
        run_ids.append(rid)
    for sid in sessions.values():
        recorder.end_session(sid, status="completed")
    return run_ids
