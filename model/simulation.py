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
from soclab.levels.engine import DT, Engine
from soclab.levels.level import Level
from soclab.levels.study import END_OF_TRIAL
from soclab.model import judgement
from soclab.model.agent import TRIAL_PROBES, SoCAgent
from soclab.model.params import ModelParams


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
    database keeps it next to the rating.
    """
    if isinstance(seeds, int | np.integer | np.random.SeedSequence):
        seeds = [seeds]
    seeds = list(seeds)
    n = len(seeds)
    eng = Engine(level, n_ships=n)
    obs = eng.reset(seeds)
    agent = SoCAgent(level, params, seeds)
    agent.reset(obs)
    limit = max_ticks if max_ticks is not None else int(np.ceil(level.time_limit / DT)) + 2
    active = np.ones(n, dtype=bool)
    sum_ll = np.zeros(n)
    sum_hl = np.zeros(n)
    ticks = np.zeros(n, dtype=np.int64)
    traces: dict[str, list[np.ndarray]] = {k: [] for k in TRACE_KEYS} if record_internals else {}
    frame_keys = ("x", "y", "action", "drift", "crashed", "suspended")
    frames: dict[str, list[np.ndarray]] = {k: [] for k in frame_keys} if record_frames else {}
    events: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    selections: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    probes: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    active_ticks: list[np.ndarray] = []
    all_active = True  # while no run has ended, the masks below are skipped
    names = [p.name for p in level.probes]
    end_probe = names.index(END_OF_TRIAL) if END_OF_TRIAL in names else None
    for _ in range(limit):
        u = agent.act(obs)
        res = eng.step(u)
        obs = eng.observe()
        if all_active:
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
            for k in frame_keys:
                frames[k].append(np.array(getattr(res, k), copy=True))
        for ev in agent.events():
            i = ev["agent"]
            if active[i]:
                e = {k: v for k, v in ev.items() if k != "agent"}
                e["tick"] = res.tick
                events[i].append(e)
                if ev["kind"] == "strategy_selected":
                    selections[i].append(e)
        due = np.flatnonzero(res.probe >= 0) if res.probe.max() >= 0 else ()
        asked = [(int(i), int(res.probe[i])) for i in due]
        if end_probe is not None and np.count_nonzero(res.truncated):
            # a trial cut short by its time limit still gets its end-of-trial question,
            # at the tick it ends, as the participant app asks it
            asked += [(int(i), end_probe) for i in np.flatnonzero(res.truncated)]
        if asked:
            _answer_probes(agent, level, asked, res.tick, probe_scale, probes, events)
        ended = res.terminated | res.truncated
        if np.count_nonzero(ended):
            active = active & ~ended
            all_active = False
            if not np.count_nonzero(active):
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


def _answer_probes(
    agent: SoCAgent,
    level: Level,
    asked: list[tuple[int, int]],
    tick: int,
    scale: str,
    probes: list[list[dict[str, Any]]],
    events: list[list[dict[str, Any]]],
) -> None:
    """Answer the (agent, probe index) pairs due this tick; one call per scope."""
    for scope in ("since_last", "trial"):
        pairs = [
            (i, k) for i, k in asked if (level.probes[k].name in TRIAL_PROBES) == (scope == "trial")
        ]
        if not pairs:
            continue
        ans = agent.answer_probe(scale, scope, [i for i, _ in pairs])
        for a, (i, k) in enumerate(pairs):
            hl = float(ans["hl_soc"][a])
            name = level.probes[k].name
            j = float(ans["judgement"][a])
            probes[i].append(
                {
                    "tick": tick,
                    "probe": k,
                    "name": name,
                    "scale": scale,
                    "rating": float(ans["rating"][a]),
                    "ll_soc": float(ans["ll_soc"][a]),
                    "hl_soc": None if np.isnan(hl) else hl,
                    "judgement": j,
                    "worst": float(ans["worst"][a]),
                    "final": float(ans["final"][a]),
                    "scope": scope,
                }
            )
            events[i].append(
                {
                    "kind": "probe_judgement",
                    "probe": name,
                    "form": judgement.DEFAULT_FORM,
                    "scope": scope,
                    "judgement": j,
                    "worst": float(ans["worst"][a]),
                    "final": float(ans["final"][a]),
                    "tick": tick,
                }
            )
