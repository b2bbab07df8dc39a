"""The SoC agent: N model agents in lockstep on the batched engine.

``SoCAgent`` couples the SCL (every tick) with the CCL (one production per 50 ms);
``simulate`` (model/simulation.py) runs the engine and the agent to the end of a level
and collects what an analysis needs. Method names follow the inference steps (pymdp style)::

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
from typing import Any

import numpy as np
from soclab.common.clock import DT
from soclab.common.errors import BadInput
from soclab.common.seeding import stream_seed
from soclab.levels.level import Level
from soclab.levels.observation import Observation
from soclab.levels.study import END_OF_TRIAL
from soclab.model import judgement, perception
from soclab.model.ccl import CCL
from soclab.model.memory import STRATEGY_NAMES
from soclab.model.movement import BIAS_NAMES, BIAS_NONE
from soclab.model.npfast import count_nonzero
from soclab.model.params import ModelParams
from soclab.model.scl import SCL

#: Spawn-key suffix of the agent's generator, so it never meets the engine's streams.
AGENT_STREAM = 0x50C
#: Probe names whose question is about the whole trial (scope ``trial``); every other
#: probe asks about the time since the previous one (docs/design.md §4.6).
TRIAL_PROBES = (END_OF_TRIAL, "level_end")


def rating_from_judgement(j: np.ndarray, scale: str) -> np.ndarray:
    """The default mapping of a judgement j in [0, 1] onto the scale (docs/design.md §4.6).

    1-7: ``round(1 + 6·j)`` (halves up); 0-100: ``100·j``. A person's own mapping (cut
    points) is fitted in analysis/ordinal.py; this is the model's until one is given.
    """
    if scale == "1-7":
        return np.floor(1.0 + 6.0 * j + 0.5)
    if scale in ("0-100", "100"):
        return 100.0 * j
    raise BadInput(f"probe scale: must be '1-7' or '0-100', got {scale!r}")


def agent_seed(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    """The agent's own SeedSequence for a run seed (distinct from the engine's children)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return stream_seed(ss, AGENT_STREAM)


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
        log_precision: bool = True,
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
        # (log_precision=False: no internals are read, a fixed K skips eq. 3's error pool)
        self.scl = SCL(
            self.params,
            DT,
            level.steer_speed,
            [agent_seed(s) for s in self.seeds],
            log_precision=log_precision,
        )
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
        # What a retrospective judgement needs (model/judgement.py), one row per tick:
        # LL and HL SoC, and the crashes and strategy changes the model registered. The
        # event rows are written only on the (rare) ticks with an event.
        cap = int(np.ceil(self.level.time_limit / DT)) + 3
        self._ll = np.zeros((cap, self.n))
        self._hl = np.full((cap, self.n), np.nan)
        self._crash = np.zeros((cap, self.n), dtype=bool)
        self._switch = np.zeros((cap, self.n), dtype=bool)
        self._n_selected = np.zeros(self.n, dtype=np.int64)
        self._period_start = np.zeros(self.n, dtype=np.int64)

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
        if self.ccl is not None:
            self.ccl.tick(obs, self.scl.ll_soc, crashed)
            if self.all_ccl:
                goal, bias = self.ccl.goal_x, self.ccl.bias
            else:
                goal = np.where(self.ccl_on, self.ccl.goal_x, goal)
                bias = np.where(self.ccl_on, self.ccl.bias, BIAS_NONE)
        if self.any_ccl:  # (the baseline's goal is its own course, which the SCL keeps)
            goal = self.vision.clip_goal(obs, goal)
        u = self.scl.step(obs.x, crashed, goal, bias)
        self.goal, self.bias = self.scl.goal, bias
        self._remember(crashed)
        self.tick += 1
        self._obs = obs
        return u

    def _remember(self, crashed: np.ndarray) -> None:
        """Keep this tick's LL/HL SoC, crash and strategy-change marks for the judgement."""
        t = self.tick
        if t >= self._ll.shape[0]:  # a longer run than the time limit allows: grow
            for name in ("_ll", "_hl", "_crash", "_switch"):
                a = getattr(self, name)
                setattr(self, name, np.concatenate([a, np.zeros_like(a)]))
            self._hl[t:] = np.nan
        self._ll[t] = self.scl.ll_soc
        if count_nonzero(crashed):
            self._crash[t] = crashed
        ccl = self.ccl
        if ccl is not None:
            self._hl[t] = ccl.hl_soc
            if ccl.has_events and count_nonzero(ccl.selected):
                sel = ccl.selected
                # the first selection sets a strategy; only later ones change it
                self._switch[t] = sel & (self._n_selected > 0)
                self._n_selected += sel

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
    def answer_probe(
        self,
        scale: str = "1-7",
        scope: str = "since_last",
        agents: Sequence[int] | np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """The model's probe answer (docs/design.md §4.6): a retrospective judgement.

        The model judges its own experience of control over the period the probe asks
        about, ``scope`` ``since_last`` (from the tick after its previous probe, the
        first from the trial start) or ``trial`` (the whole trial so far), with
        :func:`model.judgement.judge` in the chosen form (:data:`judgement.DEFAULT_FORM`,
        peak-end, default parameters; model/NOTES.md "Retrospective judgement"), and
        maps it onto the scale by :func:`rating_from_judgement` (1-7: round(1 + 6·j)).
        ``agents``: the agents asked (default all); the arrays are in that order.
        The answer also holds the raw LL and HL SoC at the probe tick, the judgement
        and its two peak-end parts (``worst`` and ``final`` moment), so that a fit can
        free the peak weight without re-simulating. A probe starts the next period.
        """
        if scope not in ("since_last", "trial"):
            raise BadInput(f"probe scope: must be 'since_last' or 'trial', got {scope!r}")
        rating_from_judgement(np.zeros(0), scale)  # a bad scale fails before any state changes
        idx = np.arange(self.n) if agents is None else np.asarray(agents, dtype=np.int64)
        ll_now = self.scl.ll_soc[idx].copy()
        hl_now = self.ccl.hl_soc[idx].copy() if self.ccl is not None else np.full(len(idx), np.nan)
        hl_now = np.where(self.ccl_on[idx], hl_now, np.nan)
        end = max(self.tick, 1)
        if self.tick == 0:  # asked before the first tick: nothing to judge but the start
            self._remember(np.zeros(self.n, dtype=bool))
        start = np.zeros(len(idx), dtype=np.int64)
        if scope == "since_last":
            start = np.minimum(self._period_start[idx], end - 1)
        hl = np.where(self.ccl_on[idx][:, None], self._hl[:end, idx].T, np.nan)
        m = judgement.momentary(
            self._ll[:end, idx].T, hl, self._crash[:end, idx].T, self._switch[:end, idx].T, dt=DT
        )
        worst, final = judgement.peak_end_parts(m, start, np.full(len(idx), end), dt=DT)
        j = judgement.peak_end_combine(worst, final)
        self._period_start[idx] = end
        return {
            "rating": rating_from_judgement(j, scale),
            "judgement": j,
            "worst": worst,
            "final": final,
            "ll_soc": ll_now,
            "hl_soc": hl_now,
            "scale": np.full(len(idx), scale),
        }
