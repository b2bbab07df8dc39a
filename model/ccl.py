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
    set-goal          action intention -> goal x and compensation bias for the SCL
    monitor-soc       HL SoC < threshold and >= 300 ms since the last selection -> select

So a new situation changes the goal four cycles (150–200 ms) after it comes into
view, never in the tick it appears. HL SoC is updated every cycle (eq. 7).

Everything is held in (N,) arrays; a cycle is a handful of masked numpy updates, and
per-agent Python runs only to format the (rare) events.
"""

from __future__ import annotations

import numpy as np
from soclab.common.clock import TICK_HZ
from soclab.levels.level import Level
from soclab.model import perception
from soclab.model.memory import (
    DISTURBANCE_NAMES,
    POSITION_NAMES,
    STRATEGY_CODES,
    STRATEGY_NAMES,
    load_memory,
)
from soclab.model.params import ModelParams

# decision states of the goal buffer
IDLE, RETRIEVING, SELECT, EXECUTE = 0, 1, 2, 3
STATE_NAMES = ("idle", "retrieving", "select", "execute")
S_AO, S_OA, S_AOO, S_OOA, S_OAO, S_A, S_STAY = (STRATEGY_CODES[s] for s in STRATEGY_NAMES)
#: Noise draws kept per agent for retrievals (reused cyclically past this many).
NOISE_BANK = 256
#: HL SoC is held as integer tenths so that eq. 7 moves it in exact steps of 0.1.
TENTHS = 10
# 0-d arrays of the constants (numpy converts a Python number anew in every call)
_C_0, _C_TENTHS, _C_TENTH = np.array(0), np.array(TENTHS), np.array(1.0 / TENTHS)


def hl_soc_update(hl_tenths: np.ndarray, ll_soc: np.ndarray) -> np.ndarray:
    """Eq. 7, every 50 ms: +0.1 if LL > HL; −0.1 if LL < HL − 0.1; clipped to [0, 1].

    HL SoC is held in integer tenths (``hl_tenths``) so that it moves in exact
    steps of 0.1 and never accumulates rounding error.
    """
    hl = hl_tenths / _C_TENTHS
    step = np.subtract(ll_soc > hl, ll_soc < hl - _C_TENTH, dtype=np.int64)
    return np.minimum(np.maximum(hl_tenths + step, _C_0), _C_TENTHS)


def monitor_triggers(
    hl_soc: np.ndarray, threshold: np.ndarray, since_selection: np.ndarray, window: float
) -> np.ndarray:
    """Action monitoring (§3.4.4): HL SoC below the CCL threshold, outside the 300 ms window."""
    return (hl_soc < threshold) & (since_selection >= window)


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
        self.hl_tenths = np.full(n, int(round(initial_soc * TENTHS)), dtype=np.int64)
        self._hl_of: np.ndarray | None = None  # the hl_tenths that self._hl was computed from
        # situated state (encoded situation and its geometry); -1 = nothing encoded yet
        self.sit_formation = np.full(n, -1, dtype=np.int64)
        self.sit_lead = np.full(n, -2, dtype=np.int64)
        self.sit_disturbance = np.full(n, -1, dtype=np.int64)
        self.sit_position = np.zeros(n, dtype=np.int64)
        self.sit_xmin = obs.x.copy()
        self.sit_xmax = obs.x.copy()
        self.sit_free = obs.x.copy()
        self.crash_flag = np.zeros(n, dtype=bool)
        # retrieval / action field
        self.field = np.full((n, self.field_cap), -1, dtype=np.int64)
        self.field_n = np.zeros(n, dtype=np.int64)
        self.n_retrievals = np.zeros(n, dtype=np.int64)
        # action intention and goal
        self.intention = np.full(n, -1, dtype=np.int64)
        self.intention_reason = np.zeros(n, dtype=np.int64)  # 0 situation, 1 monitor, 2 regenerate
        self.strategy = np.full(n, -1, dtype=np.int64)
        self.goal_x = obs.x.copy()
        self.bias = np.zeros(n, dtype=np.int64)
        #: the ship x the CCL perceived at its last cycle: its strategy's view of the ship
        self.seen_x = obs.x.copy()
        self.last_selection = np.full(n, -np.inf)
        self.n_selections = np.zeros(n, dtype=np.int64)
        self._ev_selected = np.zeros(n, dtype=bool)
        self._ev_rebuilt = np.zeros(n, dtype=bool)
        self._ev_tick = False

    @property
    def hl_soc(self) -> np.ndarray:
        """HL SoC in [0, 1] (read-only; computed once per change of ``hl_tenths``)."""
        if self._hl_of is not self.hl_tenths:
            self._hl = self.hl_tenths / TENTHS
            self._hl.setflags(write=False)
            self._hl_of = self.hl_tenths
        return self._hl

    # ------------------------------------------------------------------- tick
    def tick(self, obs, ll_soc: np.ndarray, crashed: np.ndarray) -> None:
        """Advance one engine tick; on every ``cycle``-th tick one production fires."""
        if np.count_nonzero(crashed):
            self.crash_flag |= crashed
        if self._ev_tick:
            self._ev_selected[:] = False
            self._ev_rebuilt[:] = False
            self._ev_tick = False
        fire = self.t % self.cycle == 0
        self.t += 1
        self.time = self.t / TICK_HZ
        if fire:
            self._cycle(obs, ll_soc)

    def _cycle(self, obs, ll_soc: np.ndarray) -> None:
        now = self.time
        self.seen_x = obs.x.copy()
        self.hl_tenths = hl_soc_update(self.hl_tenths, ll_soc)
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
        any_changed = np.count_nonzero(changed)
        if any_changed:
            self.sit_formation = np.where(changed, code, self.sit_formation)
            self.sit_lead = np.where(changed, form["lead_id"], self.sit_lead)
            self.sit_disturbance = np.where(changed, disturbance, self.sit_disturbance)
            self.sit_position = np.where(changed, self.vision.position(obs), self.sit_position)
            self.sit_xmin = np.where(changed, form["xmin"], self.sit_xmin)
            self.sit_xmax = np.where(changed, form["xmax"], self.sit_xmax)
            self.sit_free = np.where(changed, free_x, self.sit_free)
            self.crash_flag = self.crash_flag & ~changed
            self.intention_reason = np.where(changed, 0, self.intention_reason)

        # production 5: monitor-soc
        since = now - self.last_selection
        monitor = monitor_triggers(self.hl_soc, self.threshold, since, self.window)
        if not any_changed and not np.count_nonzero(state):
            # the usual cycle: nothing new and every agent idle, so only monitor-soc can
            # fire (the masks below would all be empty; skipping them changes nothing)
            if np.count_nonzero(monitor):
                self.state = np.where(monitor, SELECT, state)
                self.intention_reason = np.where(monitor, 1, self.intention_reason)
            return
        rest = ~changed
        monitor &= rest & (state == IDLE)
        # production 2: build-field (retrieval completes one cycle after the request)
        build = rest & (state == RETRIEVING)
        # production 3: select-strategy
        select = rest & (state == SELECT)
        # production 4: set-goal
        execute = rest & (state == EXECUTE)

        if np.count_nonzero(build):
            self._build_field(build)
        new_state = state.copy()
        if np.count_nonzero(select):
            empty = select & (self.field_n == 0)
            take = select & ~empty
            first = self.field[:, 0]
            self.intention = np.where(take, first, self.intention)
            self.field[take, :-1] = self.field[take, 1:]
            self.field[take, -1] = -1
            self.field_n = np.where(take, self.field_n - 1, self.field_n)
            new_state = np.where(take, EXECUTE, new_state)
            # regenerate an empty field (paper §3.4.1, solution 1)
            new_state = np.where(empty, RETRIEVING, new_state)
            self.intention_reason = np.where(empty, 2, self.intention_reason)
        if np.count_nonzero(execute):
            goal = strategy_goal(
                self.intention, self.sit_xmin, self.sit_xmax, self.sit_free, obs.x, self.offset
            )
            self.goal_x = np.where(execute, goal, self.goal_x)
            self.bias = np.where(execute, np.maximum(self.sit_disturbance, 0), self.bias)
            self.strategy = np.where(execute, self.intention, self.strategy)
            self.last_selection = np.where(execute, now, self.last_selection)
            self.n_selections += execute
            self._ev_selected = execute & self.enabled
            self._ev_tick = True
            new_state = np.where(execute, IDLE, new_state)
        new_state = np.where(build, SELECT, new_state)
        new_state = np.where(monitor, SELECT, new_state)
        self.intention_reason = np.where(monitor, 1, self.intention_reason)
        new_state = np.where(changed, RETRIEVING, new_state)
        self.state = new_state

    def _build_field(self, mask: np.ndarray) -> None:
        """Retrieve <= field_size strategies for the encoded situation, best first."""
        f = np.maximum(self.sit_formation, 0)
        d = np.maximum(self.sit_disturbance, 0)
        rel = self.memory.reliability[f, d, self.sit_position]  # (N, 7)
        rows = np.arange(self.n)
        noise = self._noise[rows, self.n_retrievals % NOISE_BANK]
        eligible = rel >= self.memory.threshold
        act = np.where(eligible, rel + noise, -np.inf)
        order = np.argsort(-act, axis=1, kind="stable")[:, : self.field_cap]
        ok = np.take_along_axis(eligible, order, axis=1)
        fld = np.where(ok, order, -1)
        n_ok = ok.sum(axis=1)
        # nothing reliable enough: fall back to "stay" (ACT-R retrieval failure heuristic)
        fld[:, 0] = np.where(n_ok == 0, S_STAY, fld[:, 0])
        n_ok = np.maximum(n_ok, 1)
        self.field = np.where(mask[:, None], fld, self.field)
        self.field_n = np.where(mask, n_ok, self.field_n)
        self.n_retrievals += mask
        self._ev_rebuilt = mask & self.enabled
        self._ev_tick = True

    # ----------------------------------------------------------------- events
    @property
    def events(self) -> list[dict]:
        """This tick's events (strategy selected, action field rebuilt), per agent index."""
        out: list[dict] = []
        if not self._ev_tick:
            return out
        reasons = ("situation", "monitor", "regenerate")
        for i in np.flatnonzero(self._ev_rebuilt):
            out.append(
                {
                    "agent": int(i),
                    "kind": "action_field_rebuilt",
                    "field": [STRATEGY_NAMES[c] for c in self.field[i] if c >= 0],
                    "formation": perception.FORMATION_NAMES[self.sit_formation[i]],
                    "disturbance": DISTURBANCE_NAMES[max(self.sit_disturbance[i], 0)],
                    "position": POSITION_NAMES[self.sit_position[i]],
                }
            )
        for i in np.flatnonzero(self._ev_selected):
            out.append(
                {
                    "agent": int(i),
                    "kind": "strategy_selected",
                    "strategy": STRATEGY_NAMES[self.strategy[i]],
                    "goal_x": float(self.goal_x[i]),
                    "bias": DISTURBANCE_NAMES[self.bias[i]],
                    "reason": reasons[self.intention_reason[i]],
                    "hl_soc": float(self.hl_soc[i]),
                }
            )
        return out
