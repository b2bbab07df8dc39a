"""Sensorimotor control layer (SCL), batched over agents (paper §3.2, §3.1.3, §3.4.3).

The SCL's hypotheses are **movements and their strength in two directions**
(§3.4.3): 61 bins of lateral velocity, −30 … +30 bins of 4 px/s (1 bin = 1 px per
250 ms evaluation window), so that ±30 bins is the steering speed. Per tick and
per agent :meth:`SCL.step` runs four named steps:

1. :meth:`SCL.perceive` — the ship's perceived x; the forward model predicts it
   from the keys the SCL believes it pressed, and the prediction error updates
   the inferred deviating force (drift) d̂ (§3.2: "a force … inferred from the
   deviation to the predicted action's consequence").
2. :meth:`SCL.infer` (eq. 1–4) — two distributions over the movement hypotheses:
   the CCL's **strategy** top-down (P⁺: the movement toward the CCL's goal, with
   the compensation bias the CCL chose for the announced disturbance) and the
   **reaction** bottom-up (P⁻: the movement toward the goal that compensates the
   inferred drift). Eq. 4, 3, 2 give F, π and (for the baseline) K; eq. 1 mixes
   them, P = P⁺ + K (P⁻ − P⁺); the command is the posterior mean movement, so it
   moves continuously from the strategy (K = 0) to the reaction (K = 1) and K = 0.5
   weighs both equally (§4.1).
3. :meth:`SCL.evaluate_control` (eq. 5–6) — once per evaluation window, p(m′) is the
   Gaussian likelihood of the perceived movement over the window under the movement
   intended toward the current goal; LL SoC is updated with the same K.
4. :meth:`SCL.plan_motor` — the commanded movement becomes left / none / right keys
   (§4: no inertia), pressed and held as a person does (model/motor.py), then the
   optional motor delay and jitter.

The baseline (SCL only, §4.1) has no strategy and no goal of its own but its course:
it holds the lateral position it has (at the start, and where a crash put it back)
and compensates the drift around it, as COMPAS's SCL does with intention 0. Its P⁺ is
its own last posterior (the empirical prior), its K the dynamic gain of eq. 2.

All state is held in (N,) and (N, 61) arrays; the per-tick path has no per-agent
Python loop and no reduction across agents, so an agent's numbers are the same in a
batch of 1 and of 1000. Choices and their reasons: ``model/NOTES.md``.

The SCL's equation functions and movement table are in ``model/movement.py``, its
noise bank in ``model/noise.py``, its keys and their delay and jitter in
``model/motor.py`` (the SCL's step that presses them in ``model/scl_motor.py``), its evaluation windows (eq. 5–6) in ``model/control_window.py`` and
the forward model's drift filter in ``model/drift_filter.py`` (one job per module);
callers import those names from there.
"""

from __future__ import annotations

import numpy as np
from soclab.common.kernels import use_compiled
from soclab.model import belief
from soclab.model.control_window import ControlWindow, kernel_variance
from soclab.model.drift_filter import DriftFilter
from soclab.model.motor import HoldKeys, MotorQueue, PulseKeys
from soclab.model.movement import (
    BIAS_STOCHASTIC,
    STOCHASTIC_WIDENING,
    MovementTable,
    compensation_bias,
    intended_velocity,
)
from soclab.model.noise import MOTOR_STREAM, PERCEPTION_STREAM, NoiseBank
from soclab.model.npfast import count_nonzero
from soclab.model.params import ModelParams
from soclab.model.scl_motor import MotorPlanning


class SCL(MotorPlanning):
    """The sensorimotor layers of N agents; see the module docstring for one tick."""

    def __init__(
        self,
        params: list[ModelParams],
        dt: float,
        steer_speed: float,
        seeds: list[np.random.SeedSequence] | None = None,
        log_precision: bool = True,
        *,
        compiled: bool | None = None,
    ) -> None:
        p0 = params[0]
        #: whether π (eq. 3) is kept for every tick even where a fixed K does not use it
        self.log_precision = log_precision
        #: perceive and infer (eq. 1-4) in compiled kernels (model/scl_kernels.py), else numpy
        self.compiled = use_compiled(compiled)
        self.n = len(params)
        self.dt = dt
        self.steer = float(steer_speed)
        self.W = p0.window_ticks
        self.n_half = p0.n_half
        self.hyp = np.arange(-p0.n_half, p0.n_half + 1, dtype=np.float64)
        self.n_hyp = self.hyp.size
        self.history = p0.history
        #: px/s per bin (1 bin = 1 px of movement per evaluation window)
        self.bin_speed = 1.0 / (self.W * dt)
        self.vmax = min(self.steer, self.n_half * self.bin_speed)
        self._inv_bin_speed = 1.0 / self.bin_speed
        self._key_step = self.steer * self.dt  # px per tick of a pressed key
        self._acc_bounded = self.steer >= self.n_half * self.bin_speed
        self._bin_speeds = self.hyp * self.bin_speed
        # 0-d arrays of the per-tick constants (see MovementTable: same float64 arithmetic,
        # without converting a Python float in every numpy call)
        self._c_dt = np.array(self.dt)
        self._c_key_step = np.array(self._key_step)
        self._c_inv_bin = np.array(self._inv_bin_speed)
        self.move_sigma = p0.move_sigma
        self.soc_sigma = p0.soc_sigma
        self.approach_s = p0.approach_s
        self.drift_q = p0.drift_q
        self.initial_soc = p0.initial_soc
        self.colour_speeds = np.array([0.0, *p0.colour_speeds, 0.0])
        k = np.array([np.nan if p.k is None else p.k for p in params], dtype=np.float64)
        self.dynamic = np.isnan(k)
        self.all_dynamic = bool(self.dynamic.all())
        self.k_fixed = np.where(self.dynamic, 0.0, k)
        self.any_dynamic = bool(self.dynamic.any())
        self.has_strategy = np.array([p.uses_ccl for p in params])
        self.any_strategy = bool(self.has_strategy.any())
        self.all_strategy = bool(self.has_strategy.all())
        # sensorimotor noise (NOTES.md, "Sensorimotor noise"), shared by the batch
        self.perception_sigma = float(p0.perception_noise)
        self.delay = int(p0.motor_delay_ticks)
        self.jitter = float(p0.motor_jitter)
        self.key_hold = bool(p0.key_hold)
        self._press = (
            p0.press_tolerance,
            max(1, int(round(p0.min_press_s / dt))),
            int(round(p0.refractory_s / dt)),
            None if p0.max_press_s is None else max(1, int(round(p0.max_press_s / dt))),
            max(1, int(round(p0.rekey_s / dt))),
        )
        self._lead_delay_s = self.delay * dt
        self._c_lead_delay = np.array(self._lead_delay_s)
        self._c_approach = np.array(self.approach_s)
        self.seeds = seeds
        if (self.perception_sigma > 0 or self.jitter > 0) and (
            seeds is None or len(seeds) != self.n
        ):
            raise ValueError("SCL noise needs one agent SeedSequence per agent")
        # the eq. 6 kernel (model/control_window.py); each key change adds jitter x key-tick²
        kernel = kernel_variance(
            self.soc_sigma, self.perception_sigma, p0.press_tolerance if self.key_hold else None
        )
        self._window = ControlWindow(self.n, self.W, kernel, self.jitter * self._key_step**2)
        # movement distributions over a range wide enough for any goal pull and drift
        reach = 3.0 * self.n_half
        self._table = MovementTable.shared(self.move_sigma, self.hyp, reach)
        self._table_wide = MovementTable.shared(
            self.move_sigma * STOCHASTIC_WIDENING, self.hyp, reach
        )
        if self.compiled:  # (numba is imported at the first compiled SCL, not before)
            from soclab.model import scl_compiled

            tab = self._table
            self._sk = scl_compiled
            self._ktables = (tab.p, tab.logp, self._table_wide.p)
            self._kscalars = scl_compiled.kernel_scalars(
                self.approach_s, self.vmax, self._inv_bin_speed, tab.STEPS, tab._offset
            )

    # ------------------------------------------------------------------ reset
    def reset(self, x: np.ndarray) -> None:
        n = self.n
        x = np.asarray(x, dtype=np.float64)
        self.t = 0
        self.perceived_x = x.copy()
        self.x_hat = x.copy()  # forward model's position estimate
        self.drift_hat = np.zeros(n)  # inferred deviating force, px/s
        self._filter = DriftFilter(self.dt, self.perception_sigma**2, self.drift_q)
        self._window.reset(x, self.initial_soc)  # the evaluation windows of eq. 5-6
        #: the baseline's own course: the lateral position it holds (reset after a crash)
        self.course = x.copy()
        self.post = self._table.p[self._table.index(np.zeros(n))]
        self.p_top = self.post
        self.p_bottom = self.post
        # prediction errors for eq. 3: needed by a dynamic K, or to log π (a fixed K
        # does not use them)
        track = self.any_dynamic or self.log_precision
        self._pool = belief.ErrorPool(n, self.history) if track else None
        self.k = np.where(self.dynamic, 0.5, self.k_fixed)
        self._F = np.zeros(n)
        self._pi = np.zeros(n)
        self.v_intended = np.zeros(n)
        self.v_strategy = np.where(self.has_strategy, 0.0, np.nan)
        self.v_reaction = np.zeros(n)
        self.v_command = np.zeros(n)
        self.goal = x.copy()
        self.error = np.zeros(n)
        self._keys = (
            HoldKeys(n, self._key_step, *self._press[:3], self.delay, self.dt, *self._press[3:])
            if self.key_hold
            else PulseKeys(n, self._key_step, self._acc_bounded)
        )
        self.action = np.zeros(n, dtype=np.int64)
        self.command = self.action
        #: the key the SCL believes ran last tick (its efference copy; the forward model's input)
        self.efference_key = np.zeros(n, dtype=np.int64)
        # noise streams restart with every run, so a run is a function of its seed
        self._pnoise = (
            NoiseBank(self.seeds, PERCEPTION_STREAM, "normal", self.perception_sigma)
            if self.perception_sigma > 0
            else None
        )
        self._mnoise = (
            NoiseBank(self.seeds, MOTOR_STREAM, "jitter", self.jitter) if self.jitter > 0 else None
        )
        # motor commands in flight (motor delay and jitter, model/motor.py)
        self._motor = MotorQueue(n, self.delay, self._mnoise)

    @property
    def ll_soc(self) -> np.ndarray:
        """LL SoC per agent (eq. 5), updated once per complete evaluation window."""
        return self._window.ll_soc

    @property
    def p_move(self) -> np.ndarray:
        """Eq. 6's p(m′) of each agent's last complete window."""
        return self._window.p_move

    @property
    def drift_estimate(self) -> np.ndarray:
        """The inferred drift in px/s (positive: to the right)."""
        return self.drift_hat

    # ------------------------------------------------------------------- tick
    def step(
        self,
        x: np.ndarray,
        crashed: np.ndarray,
        goal: np.ndarray,
        bias: np.ndarray,
    ) -> np.ndarray:
        """One tick for all agents: perceive → infer (eq. 1–4) → evaluate (eq. 5–6) → keys.

        ``x`` is each ship's observed position, ``crashed`` marks ships that were
        just put back after a crash, ``goal`` the movement goal (absolute x) and
        ``bias`` the disturbance class of the CCL's strategy.
        """
        crash = crashed if count_nonzero(crashed) else None  # (None: no crash, the usual)
        self.perceive(x, crash)
        self.infer(goal, bias)
        self.evaluate_control(crash)
        u = self.plan_motor()
        self.t += 1
        return u

    # 1 ----------------------------------------------------------- perceive
    def perceive(self, x: np.ndarray, crashed: np.ndarray | None) -> None:
        """Perceived x (with noise), forward-model prediction error, inferred drift.

        ``crashed`` marks the agents just put back after a crash (None: no agent was).
        """
        if self.compiled:  # the same numbers, per agent in one call
            return self._sk.perceive_compiled(self, x, crashed)
        if self._pnoise is not None:
            x = x + self._pnoise.at(self.t)  # (the bank holds sigma * N(0, 1))
        self.perceived_x = x
        if self.n == 1 and crashed is None:  # a batch of one: the same arithmetic in floats
            k0, k1 = self._filter.gains()
            pred = int(self.efference_key[0]) * self._key_step + float(self.x_hat[0])
            pred += float(self.drift_hat[0]) * self.dt
            e = float(x[0]) - pred
            self.error = np.array([e])
            self.x_hat = np.array([e * float(k0) + pred])
            self.drift_hat = np.array([e * float(k1) + float(self.drift_hat[0])])
            return
        # the forward model: where the key the SCL believes it pressed put the ship
        x_pred = self.efference_key * self._c_key_step
        x_pred += self.x_hat
        x_pred += self.drift_hat * self._c_dt
        err = x - x_pred
        if crashed is not None:  # the ship was put back: the jump is not evidence of a force
            err = np.where(crashed, 0.0, err)
            x_pred = np.where(crashed, x, x_pred)
            self.course = np.where(crashed, x, self.course)
            self._keys.restart(crashed)
        k0, k1 = self._filter.gains()
        self.error = err
        x_hat = err * k0
        x_hat += x_pred
        drift_hat = err * k1
        drift_hat += self.drift_hat
        self.x_hat, self.drift_hat = x_hat, drift_hat

    # 2 -------------------------------------------------------------- infer
    def infer(self, goal: np.ndarray, bias: np.ndarray) -> None:
        """Strategy P⁺ and reaction P⁻ over the movements, F, π, K (eq. 2–4), posterior (eq. 1).

        Both serve the same movement goal from the SCL's own position estimate; they
        differ in their compensation: the reaction counters the inferred drift, the
        strategy carries the CCL's bias for the disturbance class it assumes (§4.1: K
        "weighs the influence of CCL's compensation strategies against the automatic
        compensation"; model/NOTES.md item 8).
        """
        if self.compiled:  # the same numbers, per agent in one call
            return self._sk.infer_compiled(self, goal, bias)
        tab = self._table
        if not self.all_strategy:  # the baseline's goal is its own course
            goal = np.where(self.has_strategy, goal, self.course)
        self.goal = goal
        n = self.n
        v_int = intended_velocity(goal, self.x_hat, self.approach_s, self.vmax)
        v_react = v_int - self.drift_hat  # reaction: compensating the inferred force
        if self.any_strategy:
            v_strat = v_int  # the strategy's movement: the goal-directed one, ...
            marked = count_nonzero(bias)
            if marked:  # ... plus the CCL's compensation bias for the assumed class
                v_strat = v_int + compensation_bias(bias, self.drift_hat, self.colour_speeds)
            # both distributions in one look-up: reaction rows first, then strategy rows
            idx = tab.index(np.concatenate((v_react, v_strat)) * self._c_inv_bin)
            i_react, i_strat = idx[:n], idx[n:]
            p_both = tab.p.take(idx, axis=0)
            p_bottom, p_strategy = p_both[:n], p_both[n:]
            if marked:
                wide = bias == BIAS_STOCHASTIC
                if count_nonzero(wide):  # an unpredictable disturbance: a less precise one
                    wide_p = self._table_wide.p.take(i_strat, axis=0)
                    p_strategy = np.where(wide[:, None], wide_p, p_strategy)
            if self.all_strategy:
                p_top = p_strategy
                self.v_strategy = v_strat
            else:
                p_top = np.where(self.has_strategy[:, None], p_strategy, self.post)
                self.v_strategy = np.where(self.has_strategy, v_strat, np.nan)
        else:
            i_react = tab.index(v_react * self._c_inv_bin)
            p_bottom = tab.p.take(i_react, axis=0)
            p_top = self.post  # no CCL: the empirical prior (the SCL's last posterior)
        self.v_intended, self.v_reaction = v_int, v_react
        self.p_top, self.p_bottom, self._i_react = p_top, p_bottom, i_react
        if self._pool is not None:
            self._pool.push(p_top, p_bottom, self.t)
        self._F = self._pi = None
        if self.any_dynamic:
            K = belief.kalman_gain(self.free_energy, self.precision)  # eq. 2 (of eq. 3, 4)
            if not self.all_dynamic:
                K = np.where(self.dynamic, K, self.k_fixed)
        else:
            K = self.k_fixed
        post = belief.update(p_top, p_bottom, K)  # eq. 1
        self.k, self.post = K, post
        # the posterior mean movement: continuous in K, equal weights at K = 0.5 (NOTES 9)
        self.v_command = np.add.reduce(post * self._bin_speeds, axis=1)

    @property
    def free_energy(self) -> np.ndarray:
        """F of this tick, eq. 4 (computed when first needed: a fixed K does not use it)."""
        if self._F is None:
            self._F = belief.free_energy(self.p_top, self.p_bottom, self._table.logp[self._i_react])
        return self._F

    @property
    def precision(self) -> np.ndarray:
        """π of this tick, eq. 3, of the prediction errors pooled over ``history`` ticks."""
        if self._pi is None:  # (a fixed K does not use it either)
            if self._pool is None:
                raise RuntimeError("SCL.precision: built with log_precision=False")
            self._pi = belief.precision(self._pool.variance())
        return self._pi

    @property
    def goal_c(self) -> np.ndarray:
        """Where the command leads (logged goal_x): the spring's equilibrium, the goal shifted
        by what the command leaves of the inferred force over the approach time."""
        c = self.v_command - self.v_intended
        c += self.drift_hat
        c *= self._c_approach
        c += self.goal
        return c

    # 3 --------------------------------------------------- evaluate control
    def evaluate_control(self, crashed: np.ndarray | None) -> None:
        """LL SoC (eq. 5–6), once per complete evaluation window (model/control_window.py).

        ``crashed`` marks the agents just put back after a crash (None: no agent was).
        """
        self._window.evaluate(self.perceived_x, self.goal, self.k, self._c_key_step, crashed)
