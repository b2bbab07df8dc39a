"""The model plays a study: every trial of a participant, with that participant's seeds.

:func:`simulate_trials` runs the model (:func:`model.simulation.simulate`) on expanded
study trials (:func:`levels.study.expand`). Trials that share a level (the same
content hash) run as one batch; since the engine and the agent keep every run
independent of its batch (docs/design.md §3), a trial's run is the one it would have
alone, on the level and with the seed a participant with that code meets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from soclab.levels.study import Trial
from soclab.model.params import ModelParams
from soclab.model.simulation import SimulationResult, simulate


@dataclass(frozen=True)
class TrialRun:
    """One trial and the model's run on it (run ``i`` of ``result``)."""

    trial: Trial
    result: SimulationResult
    i: int

    def row(self) -> dict[str, Any]:
        """The trial's outcome as one JSON-ready dict."""
        r, i, t = self.result, self.i, self.trial
        hl = float(r.mean_hl_soc[i])
        return {
            "trial": t.index,
            "block": t.block,
            "level": t.base_level,
            "level_id": t.level.id,
            "level_hash": t.level_hash,
            "conditions": dict(t.conditions),
            "repetition": t.repetition,
            "seed": t.seed,
            "crashes": int(r.crashes[i]),
            "strategy_selections": int(r.strategy_selections[i]),
            "mean_ll_soc": float(r.mean_ll_soc[i]),
            "mean_hl_soc": None if np.isnan(hl) else hl,
            "probes": [
                {k: p[k] for k in ("tick", "name", "rating", "ll_soc", "hl_soc")}
                for p in r.probes[i]
            ],
        }


def simulate_trials(
    trials: Sequence[Trial],
    params: ModelParams,
    *,
    probe_scale: str = "1-7",
    record_internals: bool = False,
    record_frames: bool = False,
) -> list[TrialRun]:
    """Run the model once on each trial (same order as ``trials``)."""
    groups: dict[str, list[int]] = {}
    for k, t in enumerate(trials):
        groups.setdefault(t.level_hash, []).append(k)
    out: list[TrialRun | None] = [None] * len(trials)
    for members in groups.values():
        level = trials[members[0]].level
        result = simulate(
            level,
            params,
            [trials[k].seed for k in members],
            probe_scale=probe_scale,
            record_internals=record_internals,
            record_frames=record_frames,
        )
        for i, k in enumerate(members):
            out[k] = TrialRun(trials[k], result, i)
    return [r for r in out if r is not None]
