"""Cognitive control layer (CCL), ACT-R style and batched (paper §3.1, §3.4; design §4.3).

A serial production system with a 50 ms cycle (every ``cycle_ticks`` ticks): in each
cycle exactly one production fires per agent, chosen by the agent's decision state
and buffers. The buffers are

* **goal** — the decision state and the movement goal handed to the SCL
  (``goal_x``, compensation ``bias``);
* **situated state** — the encoded situation (obstacle formation, disturbance
  class, own position) with its geometry, LL/HL SoC and a crash flag;
* **retrieval** — the chunks retrieved from declarative memory (the action field);
* **action intention** — the strategy selected and not yet turned into a goal.

Productions (one per cycle, first match wins)::

    notice-situation  perceived situation != encoded, or a crash -> encode, request retrieval
    build-field       retrieval done -> action field = <= 3 strategies by reliability
    select-strategy   take the best strategy off the field -> action intention
                      (empty field -> request a new retrieval: regenerate, paper solution 1)
    set-goal          action intention -> goal x and compensation bias for the SCL;
                      HL SoC += soc_boost x threshold (COMPAS select-strategy-N)
    monitor-soc       HL SoC < threshold and >= 300 ms since the last selection -> select,
                      or, where no marker gives the disturbance, explain first
    explain-soc       the failing strategy is explained by a stronger hidden disturbance:
                      the assumed class goes up one step (COMPAS low-soc-*-disturbance)
                      -> select (the next strategy carries the new class as its bias)

An empty field at select-strategy lowers HL SoC by ``depletion_penalty`` (COMPAS
select-strategy-no-left); ``ModelParams.without_compas_ccl()`` turns boost, penalty and
explanation off. A new situation changes the goal four cycles (150–200 ms) after it
comes into view. HL SoC is updated every cycle (eq. 7). Everything is held in (N,)
arrays; per-agent Python runs only to format the (rare) events.
"""

from __future__ import annotations

import numpy as np
from soclab.common.clock import TICK_HZ
from soclab.levels.level import Level
from soclab.model import perception
from soclab.model.ccl_states import (
    BY_MONITOR,
    BY_REGENERATE,
    BY_SITUATION,
    EXECUTE,
    EXPLAIN,
    IDLE,
    NO_CODE,
    RETRIEVING,
    SELECT,
    UNENCODED,
    Reason,
)
from soclab.model.memory import (
    DISTURBANCE_NAMES,
    POSITION_NAMES,
    STRATEGY_CODES,
    STRATEGY_NAMES,
    load_memory,
)
from soclab.model.monitoring import (
    D_STOCHASTIC,
    HL_UNITS,
    depletion_penalty,
    escalate_disturbance,
    hl_soc_update,
    monitor_triggers,
    selection_boost,
)
from soclab.model.npfast import count_nonzero
from soclab.model.params import ModelParams

S_AO, S_OA, S_AOO, S_OOA, S_OAO, S_A, S_STAY = (STRATEGY_CODES[s] for s in STRATEGY_NAMES)
D_NONE = DISTURBANCE_NAMES.index("none")  # no disturbance (no marker, nothing explained)
#: Noise draws kept per agent for retrievals (reused cyclically past this many).
NOISE_BANK = 256


def strategy_goal(
    strategy: np.ndarray,
    xmin: np.ndarray,
    xmax: np.ndarray,
    free_x: np.ndarray,
    ship_x: np.ndarray,
    offset: float,
) -> np.ndarray:
    """Lateral goal (absolute x) of a strategy (design §4.3 table).

    aO / aOO: left of the (leftmost) obstacle; Oa / OOa: right of the (rightmost);
    OaO: between the two; a: the free lane (the cone's gap in a cone); stay: here.
    """
    return np.select(
        [
            (strategy == S_AO) | (strategy == S_AOO),
            (strategy == S_OA) | (strategy == S_OOA),
            strategy == S_OAO,
            strategy == S_A,
        ],
        [xmin - offset, xmax + offset, 0.5 * (xmin + xmax), free_x],
        default=ship_x,
    )


class CCL:
    """The cognitive layers of N agents; see the module docstring."""

    def __init__(
        self,
        params: list[ModelParams],
        level: Level,
        seeds: list[np.random.SeedSequence],
        vision: perception.Vision,
    ) -> None:
        p0 = params[0]
        self.n = len(params)
        self.cycle = p0.cycle_ticks
        self.cycle_s = p0.cycle_ticks / TICK_HZ
        self.window = p0.monitor_window_s
        self.offset = p0.strategy_offset
        self.field_cap = p0.field_size
        self.vision = vision
        self.memory = load_memory(p0.memory)
        #: baseline agents in a mixed batch carry a CCL that is never used: no events
        self.enabled = np.array([p.uses_ccl for p in params])
        self.threshold = np.array(
            [p.threshold if p.threshold is not None else -1.0 for p in params], dtype=np.float64
        )
        #: HL SoC added at each selection (HL units): soc_boost x threshold
        self.boost_units = np.rint(
            HL_UNITS * p0.soc_boost * np.maximum(self.threshold, 0.0)
        ).astype(np.int64)
        self.boosts = bool(count_nonzero(self.boost_units))
        self.penalty_units = int(round(HL_UNITS * p0.depletion_penalty))
        self.explains = bool(p0.escalate_disturbance)
        self.seeds = seeds
        noise = p0.retrieval_noise
        # ACT-R transient activation noise, drawn up front from each agent's own stream
        self._noise = np.stack(
            [
                np.random.Generator(np.random.PCG64(s)).logistic(0.0, noise, (NOISE_BANK, 7))
                if noise > 0
                else np.zeros((NOISE_BANK, 7))
                for s in seeds
            ]
        )

    # ------------------------------------------------------------------ reset
    def reset(self, obs, initial_soc: float) -> None:
        n = self.n
        self.t = 0
        self.time = 0.0
        self.state = np.full(n, IDLE, dtype=np.int64)
        self.hl_units = np.full(n, int(round(initial_soc * HL_UNITS)), dtype=np.int64)
        self._hl_of: np.ndarray | None = None  # the hl_units that self._hl was computed from
        # situated state (encoded situation and its geometry); NONE = nothing encoded yet
        self.sit_formation = np.full(n, NO_CODE, dtype=np.int64)
        self.sit_lead = np.full(n, UNENCODED, dtype=np.int64)
        #: the disturbance class the marker ahead announces (vision)
        self.sit_disturbance = np.full(n, NO_CODE, dtype=np.int64)
        #: the disturbance class the CCL assumes: the marker's, or where there is none,
        #: its explanation of a failing strategy (explain-soc); retrieval and bias use it
        self.assumed = np.full(n, D_NONE, dtype=np.int64)
        self.sit_position = np.zeros(n, dtype=np.int64)
        self.sit_xmin = obs.x.copy()
        self.sit_xmax = obs.x.copy()
        self.sit_free = obs.x.copy()
        self.crash_flag = np.zeros(n, dtype=bool)
        # retrieval / action field
        self.field = np.full((n, self.field_cap), NO_CODE, dtype=np.int64)
        self.field_n = np.zeros(n, dtype=np.int64)
        self.n_retrievals = np.zeros(n, dtype=np.int64)
        # action intention and goal
        self.intention = np.full(n, NO_CODE, dtype=np.int64)
        self.intention_reason = np.full(n, BY_SITUATION, dtype=np.int64)
        self.strategy = np.full(n, NO_CODE, dtype=np.int64)
        self.goal_x = obs.x.copy()
        self.bias = np.zeros(n, dtype=np.int64)
        self.last_selection = np.full(n, -np.inf)
        self.n_selections = np.zeros(n, dtype=np.int64)
        #: agents whose goal was set this tick (a strategy selected; valid if has_events)
        self.selected = np.zeros(n, dtype=bool)
        self._ev_rebuilt = np.zeros(n, dtype=bool)
        self._ev_explained = np.zeros(n, dtype=bool)
        #: whether this tick has any event (selection, rebuilt field, explanation)
        self.has_events = False

    @property
    def hl_soc(self) -> np.ndarray:
        """HL SoC in [0, 1] (read-only; computed once per change of ``hl_units``)."""
        if self._hl_of is not self.hl_units:
            self._hl = self.hl_units / HL_UNITS
            self._hl.setflags(write=False)
            self._hl_of = self.hl_units
        return self._hl

    # ------------------------------------------------------------------- tick
    def tick(self, obs, ll_soc: np.ndarray, crashed: np.ndarray) -> None:
        """Advance one engine tick; on every ``cycle``-th tick one production fires."""
        if count_nonzero(crashed):
            self.crash_flag |= crashed
        if self.has_events:
            self.selected = np.zeros(self.n, dtype=bool)
            self._ev_rebuilt[:] = False
            self._ev_explained[:] = False
            self.has_events = False
        fire = self.t % self.cycle == 0
        self.t += 1
        self.time = self.t / TICK_HZ
        if fire:
            self._cycle(obs, ll_soc)

    def _cycle(self, obs, ll_soc: np.ndarray) -> None:
        now = self.time
        self.hl_units = hl_soc_update(self.hl_units, ll_soc)
        state = self.state

        # vision (a parallel module): what the situation looks like now
        form = self.vision.formation(obs)
        code, free_x = form["code"], form["free_x"]
        disturbance = self.vision.marker_ahead(obs)

        # production 1: notice-situation (any state) -> encode, request retrieval
        changed = (
            (code != self.sit_formation)
            | (form["lead_id"] != self.sit_lead)
            | (disturbance != self.sit_disturbance)
            | self.crash_flag
        )
        any_changed = count_nonzero(changed)
        if any_changed:
            self.sit_formation = np.where(changed, code, self.sit_formation)
            self.sit_lead = np.where(changed, form["lead_id"], self.sit_lead)
            # a new colour (or its end) replaces the assumption; a new formation or a
            # crash keeps an explained one (COMPAS monitor-situation copies it)
            recoloured = changed & (disturbance != self.sit_disturbance)
            self.assumed = np.where(recoloured, disturbance, self.assumed)
            self.sit_disturbance = np.where(changed, disturbance, self.sit_disturbance)
            self.sit_position = np.where(changed, self.vision.position(obs), self.sit_position)
            self.sit_xmin = np.where(changed, form["xmin"], self.sit_xmin)
            self.sit_xmax = np.where(changed, form["xmax"], self.sit_xmax)
            self.sit_free = np.where(changed, free_x, self.sit_free)
            self.crash_flag = self.crash_flag & ~changed
            self.intention_reason = np.where(changed, BY_SITUATION, self.intention_reason)

        # production 5: monitor-soc
        since = now - self.last_selection
        monitor = monitor_triggers(self.hl_soc, self.threshold, since, self.window)
        if not any_changed and not count_nonzero(state):
            # the usual cycle: nothing new and every agent idle, so only monitor-soc can
            # fire (the masks below would all be empty; skipping them changes nothing)
            if count_nonzero(monitor):
                self.state = np.where(monitor, self._after_monitor(), state)
                self.intention_reason = np.where(monitor, BY_MONITOR, self.intention_reason)
            return
        rest = ~changed
        monitor &= rest & (state == IDLE)
        # production 2: build-field (retrieval completes one cycle after the request)
        build = rest & (state == RETRIEVING)
        # production 3: select-strategy
        select = rest & (state == SELECT)
        # production 4: set-goal
        execute = rest & (state == EXECUTE)
        # production 6: explain-soc
        explain = rest & (state == EXPLAIN)

        if count_nonzero(build):
            self._build_field(build)
        new_state = state.copy()
        if count_nonzero(explain):
            # the strategy failed without a visible cause: assume the next stronger
            # hidden disturbance; the next strategy from the field will carry it
            self.assumed = np.where(explain, escalate_disturbance(self.assumed), self.assumed)
            new_state = np.where(explain, SELECT, new_state)
            self._ev_explained = explain & self.enabled
            self.has_events = True
        if count_nonzero(select):
            empty = select & (self.field_n == 0)
            take = select & ~empty
            first = self.field[:, 0]
            self.intention = np.where(take, first, self.intention)
            self.field[take, :-1] = self.field[take, 1:]
            self.field[take, -1] = NO_CODE
            self.field_n = np.where(take, self.field_n - 1, self.field_n)
            new_state = np.where(take, EXECUTE, new_state)
            # regenerate an empty field (paper §3.4.1, solution 1), at a cost to HL SoC
            new_state = np.where(empty, RETRIEVING, new_state)
            self.intention_reason = np.where(empty, BY_REGENERATE, self.intention_reason)
            if self.penalty_units and count_nonzero(empty):
                self.hl_units = np.where(
                    empty, depletion_penalty(self.hl_units, self.penalty_units), self.hl_units
                )
        if count_nonzero(execute):
            goal = strategy_goal(
                self.intention, self.sit_xmin, self.sit_xmax, self.sit_free, obs.x, self.offset
            )
            self.goal_x = np.where(execute, goal, self.goal_x)
            self.bias = np.where(execute, self.assumed, self.bias)
            self.strategy = np.where(execute, self.intention, self.strategy)
            self.last_selection = np.where(execute, now, self.last_selection)
            self.n_selections += execute
            if self.boosts:
                self.hl_units = np.where(
                    execute, selection_boost(self.hl_units, self.boost_units), self.hl_units
                )
            self.selected = execute & self.enabled
            self.has_events = True
            new_state = np.where(execute, IDLE, new_state)
        new_state = np.where(build, SELECT, new_state)
        new_state = np.where(monitor, self._after_monitor(), new_state)
        self.intention_reason = np.where(monitor, BY_MONITOR, self.intention_reason)
        new_state = np.where(changed, RETRIEVING, new_state)
        self.state = new_state

    def _after_monitor(self) -> np.ndarray | int:
        """The state monitor-soc leads to: explain-soc where no marker gives the
        disturbance and a stronger one is left to assume, else select-strategy."""
        if not self.explains:
            return SELECT
        can = (self.sit_disturbance <= D_NONE) & (self.assumed < D_STOCHASTIC)
        return np.where(can, EXPLAIN, SELECT)

    def _build_field(self, mask: np.ndarray) -> None:
        """Retrieve <= field_size strategies for the encoded situation, best first."""
        f = np.maximum(self.sit_formation, 0)
        d = self.assumed
        rel = self.memory.reliability[f, d, self.sit_position]  # (N, 7)
        rows = np.arange(self.n)
        noise = self._noise[rows, self.n_retrievals % NOISE_BANK]
        eligible = rel >= self.memory.threshold
        act = np.where(eligible, rel + noise, -np.inf)
        order = np.argsort(-act, axis=1, kind="stable")[:, : self.field_cap]
        ok = np.take_along_axis(eligible, order, axis=1)
        fld = np.where(ok, order, NO_CODE)
        n_ok = ok.sum(axis=1)
        # nothing reliable enough: fall back to "stay" (ACT-R retrieval failure heuristic)
        fld[:, 0] = np.where(n_ok == 0, S_STAY, fld[:, 0])
        n_ok = np.maximum(n_ok, 1)
        self.field = np.where(mask[:, None], fld, self.field)
        self.field_n = np.where(mask, n_ok, self.field_n)
        self.n_retrievals += mask
        self._ev_rebuilt = mask & self.enabled
        self.has_events = True

    # ----------------------------------------------------------------- events
    @property
    def events(self) -> list[dict]:
        """This tick's events (disturbance assumed, action field rebuilt, strategy
        selected), per agent index."""
        out: list[dict] = []
        if not self.has_events:
            return out
        for i in np.flatnonzero(self._ev_explained):
            out.append(
                {
                    "agent": int(i),
                    "kind": "disturbance_assumed",
                    "disturbance": DISTURBANCE_NAMES[self.assumed[i]],
                    "hl_soc": float(self.hl_soc[i]),
                }
            )
        for i in np.flatnonzero(self._ev_rebuilt):
            out.append(
                {
                    "agent": int(i),
                    "kind": "action_field_rebuilt",
                    "field": [STRATEGY_NAMES[c] for c in self.field[i] if c >= 0],
                    "formation": perception.FORMATION_NAMES[self.sit_formation[i]],
                    "disturbance": DISTURBANCE_NAMES[self.assumed[i]],
                    "position": POSITION_NAMES[self.sit_position[i]],
                }
            )
        for i in np.flatnonzero(self.selected):
            out.append(
                {
                    "agent": int(i),
                    "kind": "strategy_selected",
                    "strategy": STRATEGY_NAMES[self.strategy[i]],
                    "goal_x": float(self.goal_x[i]),
                    "bias": DISTURBANCE_NAMES[self.bias[i]],
                    "reason": Reason(self.intention_reason[i]).name.lower(),
                    "hl_soc": float(self.hl_soc[i]),
                }
            )
        return out
