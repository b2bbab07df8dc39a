"""Running the model on a level: ``simulate`` and what it returns.

``simulate`` steps the batched engine and a :class:`~soclab.model.agent.SoCAgent` to
the end of a level, answers the level's probes with the agent's retrospective
judgement (docs/design.md §4.6), and collects per-run outcomes and, on request, the
per-tick internals (§4.5) and engine frames. Kept apart from the agent itself so that
the agent module holds the inference steps and this one the run around them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from soclab.common.clock import DT
from soclab.levels.level import Level
from soclab.model.agent import SoCAgent
from soclab.model.params import ModelParams
from soclab.model.run_loop import LevelRun, answer_probes, judgement_event


@dataclass
class SimulationResult:
    """Per-run outcomes of :func:`simulate` (index i = seed i)."""

    level_id: str
    seeds: list
    params: list[ModelParams]
    crashes: np.ndarray
    strategy_selections: np.ndarray
    mean_ll_soc: np.ndarray
    mean_hl_soc: np.ndarray
    ticks: np.ndarray
    selections: list[list[dict[str, Any]]] = field(default_factory=list)
    events: list[list[dict[str, Any]]] = field(default_factory=list)
    probes: list[list[dict[str, Any]]] = field(default_factory=list)
    traces: dict[str, np.ndarray] | None = None
    frames: dict[str, np.ndarray] | None = None

    def summary(self) -> list[dict[str, Any]]:
        """One JSON-ready dict per run."""
        out = []
        for i, seed in enumerate(self.seeds):
            p = self.params[i]
            out.append(
                {
                    "seed": int(seed)
                    if not isinstance(seed, np.random.SeedSequence)
                    else str(seed.entropy),
                    "variant": p.variant,
                    "k": p.k,
                    "threshold": p.threshold,
                    "crashes": int(self.crashes[i]),
                    "strategy_selections": int(self.strategy_selections[i]),
                    "strategies": [s["strategy"] for s in self.selections[i]]
                    if self.selections
                    else [],
                    "mean_ll_soc": float(self.mean_ll_soc[i]),
                    "mean_hl_soc": None
                    if np.isnan(self.mean_hl_soc[i])
                    else float(self.mean_hl_soc[i]),
                    "ticks": int(self.ticks[i]),
                }
            )
        return out


#: The step-result fields a simulation keeps per tick with ``record_frames`` (the frame
#: table's columns but ``tick`` and ``t``, which follow from the row index).
FRAME_KEYS = ("x", "y", "input", "drift", "crash", "suspended")

TRACE_KEYS = (
    "input",
    "motor_command",
    "ll_soc",
    "hl_soc",
    "k",
    "f",
    "pi",
    "drift_estimate",
    "goal_x",
    "movement_goal_x",
    "bias",
    "v_strategy",
    "v_reaction",
    "v_command",
    "p_move",
    "strategy",
    "field_size",
)


def simulate(
    level: Level,
    params: ModelParams | Sequence[ModelParams],
    seeds: Sequence[int | np.random.SeedSequence] | int,
    *,
    record_internals: bool = False,
    record_frames: bool = False,
    probe_scale: str = "1-7",
    max_ticks: int | None = None,
    engine: Any = None,
) -> SimulationResult:
    """Run the engine and N agents to the end of ``level``; one run per seed.

    The engine gets each run seed as given (so the model meets the disturbance a
    participant with that seed met); the agent spawns its own stream from it.
    With ``record_internals`` the result holds (T, N) traces of the model state
    (design §4.5); with ``record_frames`` the engine frames (x, y, input, drift,
    crash, suspended) for the recorder. Probes are answered by
    :meth:`SoCAgent.answer_probe` when the engine reaches them, and a level's
    ``end_of_trial`` probe (a study's ``after_trial``) also when a time limit ends the
    run first; each answer's judgement also goes to the run's events as a
    ``probe_judgement`` event (form, scope, judgement and its parts), so that a
    database keeps it next to the rating. ``engine``: one with ``len(seeds)`` ships in
    place of the level's own (see :class:`~soclab.model.run_loop.LevelRun`).
    """
    if isinstance(seeds, int | np.integer | np.random.SeedSequence):
        seeds = [seeds]
    seeds = list(seeds)
    n = len(seeds)
    agent = SoCAgent(level, params, seeds, log_precision=record_internals)
    run = LevelRun(level, seeds, agent, engine)
    eng = run.engine
    limit = max_ticks if max_ticks is not None else int(np.ceil(level.time_limit / DT)) + 2
    sum_ll = np.zeros(n)
    sum_hl = np.zeros(n)
    ticks = np.zeros(n, dtype=np.int64)
    traces: dict[str, list[np.ndarray]] = {k: [] for k in TRACE_KEYS} if record_internals else {}
    frames: dict[str, list[np.ndarray]] = {k: [] for k in FRAME_KEYS} if record_frames else {}
    events: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    selections: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    probes: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    active_ticks: list[np.ndarray] = []
    names = [p.name for p in level.probes]
    for _ in range(limit):
        res = run.step(run.decide())
        active = run.active
        if run.all_active:
            sum_ll += agent.scl.ll_soc
            if agent.ccl is not None:
                sum_hl += agent.ccl.hl_soc
            ticks += 1
        else:
            sum_ll += np.where(active, agent.scl.ll_soc, 0.0)
            if agent.ccl is not None:
                sum_hl += np.where(active, agent.ccl.hl_soc, 0.0)
            ticks += active
        if record_internals:
            internals = agent.internals()
            for k in TRACE_KEYS:
                traces[k].append(np.array(internals[k], copy=True))
            active_ticks.append(active.copy())
        if record_frames:
            for k in FRAME_KEYS:
                frames[k].append(np.array(getattr(res, k), copy=True))
        for i, e in run.model_events():
            events[i].append(e)
            if e["kind"] == "strategy_selected":
                selections[i].append(e)
        asked = run.probes_due()
        if asked:
            pairs = [(i, names[k]) for i, k in asked]
            for j, ans in answer_probes(agent, pairs, res.tick, probe_scale):
                i, k = asked[j]
                probes[i].append(ans | {"probe": k})
                events[i].append(judgement_event(ans))
        if run.retire():
            break
    n_sel = np.array([len(s) for s in selections], dtype=np.int64)
    denom = np.maximum(ticks, 1)
    result = SimulationResult(
        level_id=level.id,
        seeds=seeds,
        params=agent.params,
        crashes=eng.crashes.copy(),
        strategy_selections=n_sel,
        mean_ll_soc=sum_ll / denom,
        mean_hl_soc=np.where(agent.ccl_on, sum_hl / denom, np.nan),
        ticks=ticks,
        selections=selections,
        events=events,
        probes=probes,
    )
    if record_internals:
        result.traces = {k: np.stack(v) for k, v in traces.items()}
        result.traces["active"] = np.stack(active_ticks)
    if record_frames:
        result.frames = {k: np.stack(v) for k, v in frames.items()}
    return result
