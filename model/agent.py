"""The SoC agent: N model agents in lockstep on the batched engine.

``SoCAgent`` couples the SCL (every tick) with the CCL (one production per 50 ms);
``simulate`` runs the engine and the agent to the end of a level and collects what
an analysis needs. Method names follow the inference steps (pymdp style)::

    agent = SoCAgent(level, ModelParams.full(k=0.5, threshold=0.5), seeds)
    obs = engine.reset(seeds); agent.reset(obs)
    while not done:
        u = agent.act(obs)        # infer states, evaluate control, choose keys
        res = engine.step(u); obs = engine.observe()
        agent.internals()         # per-tick LL/HL SoC, K, F, pi, drift estimate, goal ...

Every agent has its own parameters and its own ``numpy.random.Generator`` (spawned
from its run seed), and no computation mixes agents, so a trajectory is the same at
batch size 1 and 1000.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from soclab.common.errors import BadInput
from soclab.levels.engine import DT, Engine, Observation
from soclab.levels.format import Level
from soclab.model import perception
from soclab.model.ccl import CCL, STRATEGY_NAMES
from soclab.model.params import ModelParams
from soclab.model.scl import BIAS_NAMES, BIAS_NONE, SCL

#: Spawn-key suffix of the agent's generator, so it never meets the engine's streams.
AGENT_STREAM = 0x50C


def agent_seed(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    """The agent's own SeedSequence for a run seed (distinct from the engine's children)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, AGENT_STREAM))


def _params_list(params: ModelParams | Sequence[ModelParams], n: int) -> list[ModelParams]:
    if isinstance(params, ModelParams):
        out = [params] * n
    else:
        out = list(params)
        if len(out) == 1:
            out = out * n
    if len(out) != n:
        raise BadInput(f"model parameters: need 1 or {n} parameter sets, got {len(out)}")
    for p in out:
        if not isinstance(p, ModelParams):
            raise BadInput(f"model parameters: expected ModelParams, got {type(p).__name__}")
        p.validated()
    key = out[0].shared_key()
    if any(p.shared_key() != key for p in out[1:]):
        raise BadInput(
            "model parameters: agents of one batch may differ only in variant, k and threshold"
        )
    return out


class SoCAgent:
    """N agents (one per seed) on one level; see the module docstring."""

    def __init__(
        self,
        level: Level,
        params: ModelParams | Sequence[ModelParams],
        seeds: Sequence[int | np.random.SeedSequence] | int,
    ) -> None:
        if isinstance(seeds, int | np.integer | np.random.SeedSequence):
            seeds = [seeds]
        self.seeds = list(seeds)
        self.n = len(self.seeds)
        self.params = _params_list(params, self.n)
        self.level = level
        p0 = self.params[0]
        self.dt = DT
        self.half_w = level.hull_width / 2
        self.half_h = level.hull_height / 2
        self.lookahead_px = p0.lookahead_s * level.descent_speed
        self.goal_margin = p0.goal_margin
        self.ccl_on = np.array([p.uses_ccl for p in self.params])
        self.any_ccl = bool(self.ccl_on.any())
        self.all_ccl = bool(self.ccl_on.all())
        self.scl = SCL(self.params, DT, level.steer_speed, [agent_seed(s) for s in self.seeds])
        self.vision: perception.Vision | None = None
        self.ccl: CCL | None = None
        self._obs: Observation | None = None

    # ------------------------------------------------------------------ reset
    def reset(self, obs: Observation) -> None:
        """Start a run from the engine's first observation."""
        self.tick = 0
        if self.vision is None:
            self.vision = perception.Vision(
                obs.rows_dy, self.lookahead_px, self.half_w, self.half_h, self.goal_margin
            )
            if self.any_ccl:
                seeds = [agent_seed(s) for s in self.seeds]
                self.ccl = CCL(self.params, self.level, seeds, self.vision)
        self.scl.reset(obs.x)
        self._prev_suspended = np.zeros(self.n, dtype=bool)
        self.goal = obs.x.copy()
        self.bias = np.zeros(self.n, dtype=np.int64)
        self.crashed = np.zeros(self.n, dtype=bool)
        if self.ccl is not None:
            self.ccl.reset(obs, self.scl.initial_soc)
        self._obs = obs

    # -------------------------------------------------------------------- act
    def act(self, obs: Observation) -> np.ndarray:
        """One tick: perceive, let the CCL fire (every 50 ms), run the SCL, return keys."""
        if self._obs is None:
            self.reset(obs)
        # a crash shows as collision suspension switching on (the ship was put back)
        crashed = obs.suspended > self._prev_suspended
        self._prev_suspended = obs.suspended
        self.crashed = crashed

        goal = self.goal
        bias = self.bias
        strategy_x = None
        if self.ccl is not None:
            self.ccl.tick(obs, self.scl.ll_soc, crashed)
            strategy_x = self.ccl.seen_x
            if self.all_ccl:
                goal, bias = self.ccl.goal_x, self.ccl.bias
            else:
                goal = np.where(self.ccl_on, self.ccl.goal_x, goal)
                bias = np.where(self.ccl_on, self.ccl.bias, BIAS_NONE)
        if not self.all_ccl:
            base = self.vision.free_gap_centre(obs)
            goal = np.where(self.ccl_on, goal, base)
        goal = self.vision.clip_goal(obs, goal)
        self.goal, self.bias = goal, bias
        u = self.scl.step(obs.x, crashed, goal, bias, strategy_x)
        self.tick += 1
        self._obs = obs
        return u

    # -------------------------------------------------------------- internals
    def internals(self) -> dict[str, np.ndarray]:
        """This tick's model state per agent (design §4.5); arrays of shape (N,)."""
        s = self.scl
        out = {
            "input": s.action,
            "motor_command": s.command,
            "ll_soc": s.ll_soc,
            "hl_soc": self.ccl.hl_soc if self.ccl is not None else np.full(self.n, np.nan),
            "k": s.k,
            "f": s.free_energy,
            "pi": s.precision,
            "drift_estimate": s.drift_estimate,
            "goal_x": s.goal_c,
            "movement_goal_x": self.goal,
            "bias": self.bias,
            "v_strategy": s.v_strategy,
            "v_reaction": s.v_reaction,
            "v_command": s.v_command,
            "p_move": s.p_move,
        }
        if self.ccl is not None:
            out["hl_soc"] = np.where(self.ccl_on, self.ccl.hl_soc, np.nan)
            out["strategy"] = np.where(self.ccl_on, self.ccl.strategy, -1)
            out["field_size"] = np.where(self.ccl_on, self.ccl.field_n, 0)
        else:
            out["strategy"] = np.full(self.n, -1, dtype=np.int64)
            out["field_size"] = np.zeros(self.n, dtype=np.int64)
        return out

    @staticmethod
    def strategy_name(code: int) -> str | None:
        """Name of a strategy code (None for -1, no strategy)."""
        return None if code < 0 else STRATEGY_NAMES[code]

    @staticmethod
    def bias_name(code: int) -> str:
        return BIAS_NAMES[code]

    def events(self) -> list[dict[str, Any]]:
        """This tick's model events (strategy selected, action field rebuilt), with agent index."""
        return [] if self.ccl is None else self.ccl.events

    # ------------------------------------------------------------------ probes
    def answer_probe(self, scale: str = "1-7") -> dict[str, np.ndarray]:
        """The model's probe answer (design §4.6) with its raw LL and HL SoC.

        On the 1–7 scale the rating is round(1 + 6·HL); on 0–100 it is 100·HL. The
        baseline has no HL SoC; it answers from its LL SoC.
        """
        ll = self.scl.ll_soc.copy()
        hl = self.ccl.hl_soc.copy() if self.ccl is not None else np.full(self.n, np.nan)
        hl = np.where(self.ccl_on, hl, np.nan)
        basis = np.where(np.isnan(hl), ll, hl)
        if scale == "1-7":
            rating = np.floor(1.0 + 6.0 * basis + 0.5)
        elif scale in ("0-100", "100"):
            rating = 100.0 * basis
        else:
            raise BadInput(f"probe scale: must be '1-7' or '0-100', got {scale!r}")
        return {"rating": rating, "ll_soc": ll, "hl_soc": hl, "scale": np.full(self.n, scale)}


# ---------------------------------------------------------------------------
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
    crash, suspended) for the recorder.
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
        if len(due):
            ans = agent.answer_probe(probe_scale)
            for i in due:
                probes[i].append(
                    {
                        "tick": res.tick,
                        "probe": int(res.probe[i]),
                        "name": level.probes[int(res.probe[i])].name,
                        "scale": probe_scale,
                        "rating": float(ans["rating"][i]),
                        "ll_soc": float(ans["ll_soc"][i]),
                        "hl_soc": None if np.isnan(ans["hl_soc"][i]) else float(ans["hl_soc"][i]),
                    }
                )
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
