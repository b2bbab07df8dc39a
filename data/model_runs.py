"""Persistence of model results: simulated and shadow-replayed runs, from plain arrays.

The one place where model output reaches the database (docs/design.md §6). It
takes plain numbers (numpy arrays, dicts, lists), never model objects, so the data
layer does not depend on the model: :mod:`experiment.model_recording` turns a
``model.simulation.SimulationResult`` or a shadow replay into :class:`ModelRun` values,
and simulations (``soclab simulate``, ``paper``) and replay (``--model``,
``--shadow``) all store them through :func:`record_model_runs`.

A model run differs from a human run only in the participant kind (``model``), the
parameters on its session and its ``model_frame`` rows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from soclab.data.columns import FRAME_DATA_COLUMNS, MODEL_DATA_COLUMNS
from soclab.data.recorder import Recorder


@dataclass(frozen=True)
class ModelSession:
    """Who a model run belongs to: one session per distinct identity."""

    participant_code: str
    model_params: Mapping[str, Any]
    config: Mapping[str, Any]
    master_seed: int = 0

    def key(self) -> tuple[str, str]:
        return self.participant_code, repr(sorted(self.model_params.items()))


@dataclass
class ModelRun:
    """One model run as plain values.

    ``frames``: arrays of :data:`data.columns.FRAME_DATA_COLUMNS` (``tick`` … ``suspended``).
    ``internals``: arrays of the model-frame columns but ``tick`` (strategy as names or
    None), aligned with ``frames["tick"]``; ``None`` to store no model frames.
    ``events``: dicts with ``kind``, ``tick`` and payload keys. ``probes``: dicts with
    ``tick``, ``probe``, ``question``, ``scale``, ``rating``, ``ll_soc``, ``hl_soc``
    (``experiment.rows.probe_record``).
    """

    session: ModelSession
    level_id: str
    level_hash: str
    seed: int
    frames: Mapping[str, np.ndarray]
    internals: Mapping[str, Any] | None = None
    events: Sequence[Mapping[str, Any]] = ()
    probes: Sequence[Mapping[str, Any]] = ()
    summary: Mapping[str, Any] = field(default_factory=dict)


def record_model_runs(rec: Recorder, runs: Sequence[ModelRun]) -> list[int]:
    """Store ``runs`` (sessions opened per identity, in order; run order = index); run ids."""
    sessions: dict[tuple[str, str], int] = {}
    ids: list[int] = []
    for order, run in enumerate(runs):
        key = run.session.key()
        if key not in sessions:
            sessions[key] = rec.start_session(
                participant_code=run.session.participant_code,
                kind="model",
                mode="sim",
                master_seed=int(run.session.master_seed),
                config=dict(run.session.config),
                model_params=dict(run.session.model_params),
            )
        rid = rec.start_run(
            sessions[key],
            level_id=run.level_id,
            level_hash=run.level_hash,
            seed=int(run.seed),
            order=order,
        )
        _record_rows(rec, rid, run)
        rec.end_run(rid, status="completed", summary=dict(run.summary))
        ids.append(rid)
    for sid in sessions.values():
        rec.end_session(sid, status="completed")
    return ids


def _record_rows(rec: Recorder, rid: int, run: ModelRun) -> None:
    fr = run.frames
    ticks = np.asarray(fr["tick"], dtype=np.int64)
    if ticks.size:
        rec.record_frames(rid, **{name: fr[name] for name in FRAME_DATA_COLUMNS})
        if run.internals is not None:
            rec.record_model_frames(
                rid, tick=ticks, **{n: run.internals[n] for n in MODEL_DATA_COLUMNS[1:]}
            )
    for ev in run.events:
        payload = {k: v for k, v in ev.items() if k not in ("kind", "tick")}
        rec.record_event(rid, int(ev["tick"]), str(ev["kind"]), payload=payload)
    for p in run.probes:
        rec.record_probe(
            rid,
            tick=int(p["tick"]),
            probe=str(p["probe"]),
            question=str(p["question"]),
            scale=str(p["scale"]),
            rating=float(p["rating"]),
            respondent="model",
            ll_soc=p.get("ll_soc"),
            hl_soc=p.get("hl_soc"),
        )
