"""Sensorimotor control layer (SCL), batched over agents (paper §3.2, §3.4.3; SPEC §4.2).

Per tick and per agent the SCL

1. **perceives** its own movement over the evaluation window (W ticks): the
   perceived displacement m′ = x_t − x_{t−W} and the intended (motor) displacement
   m_I = Σ u · steer_speed · dt of the keys it pressed in that window;
2. **infers the drift** with the belief update of eq. 1–4 over 61 hypotheses: the
   deviation, in px per window, of the ship from where its own keys alone would
   have put it (reference = the predicted position x_{t−W} + m_I). Bottom-up
   evidence P⁻ is a Gaussian likelihood around the prediction error e = m′ − m_I;
   the top-down prediction P⁺ mixes the last posterior (empirical prior) with the
   CCL's drift prediction for the announced disturbance class;
3. **evaluates control**: LL SoC, eq. 5–6, compares m′ with the movement it
   predicted (motor displacement plus the compensation it expected);
4. **acts**: a damped spring whose equilibrium is the movement goal shifted
   against the inferred drift gives a planned lateral velocity, which a dead band
   turns into the key input u ∈ {−1, 0, +1}.

All state is held in (N,) and (N, 61) arrays; the per-tick path has no per-agent
Python loop and no reduction across agents, so an agent's numbers are the same in a
batch of 1 and of 1000.
"""

from __future__ import annotations

import numpy as np
from soclab.model import belief
from soclab.model.params import ModelParams

#: Disturbance classes the CCL can announce (SPEC §4.3), by marker code.
BIAS_NONE, BIAS_WEAK, BIAS_MEDIUM, BIAS_STRONG, BIAS_STOCHASTIC = 0, 1, 2, 3, 4
BIAS_NAMES = ("none", "weak", "medium", "strong", "stochastic")
#: Centre of the CCL's drift prediction as a fraction of the hypothesis range (SPEC §4.2).
BIAS_FRACTION = {BIAS_WEAK: 0.2, BIAS_MEDIUM: 0.5, BIAS_STRONG: 1.0}


def ll_soc_likelihood(m_perceived: np.ndarray, m_intended: np.ndarray, sigma: float) -> np.ndarray:
    """Eq. 6 with peak 1: p(m′) = exp(−(m′ − m_I)² / (2σ²)).

    The paper prints a normaliser 1/√(2πσ); with it p could exceed 1 (σ < 1/2π)
    and LL SoC would leave [0, 1], which eq. 7 compares against HL SoC in [0, 1].
    COMPAS's ``gaussian()`` drops it too, so p(m′) = 1 for a perfect prediction.
    """
    d = m_perceived - m_intended
    return np.exp(-(d * d) / (2.0 * sigma * sigma))


def ll_soc_update(s_prev: np.ndarray, K: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Eq. 5: ŝ_t = ŝ_{t−1} + K_t (p(m′) − ŝ_{t−1}); stays in [0, 1] for K, p in [0, 1]."""
    return s_prev + K * (p - s_prev)


def spring_step(
    v: np.ndarray, x: np.ndarray, goal: np.ndarray, omega: float, zeta: float, dt: float
) -> np.ndarray:
    """One Euler step of the damped spring: v̇ = ω²(goal − x) − 2ζω v (SPEC §4.2).

    The spring's equilibrium is the (compensated) movement goal; ``v`` is the
    planned lateral velocity it produces (px/s).
    """
    return v * (1.0 - dt * 2.0 * zeta * omega) + (goal - x) * (dt * omega * omega)


def key_from_velocity(v: np.ndarray, dead_band: np.ndarray) -> np.ndarray:
    """Discrete key input from the planned velocity: sign(v) outside the dead band."""
    return (v > dead_band).astype(np.int64) - (v < -dead_band)


def compensated_goal(goal: np.ndarray, drift: np.ndarray, omega: float, zeta: float) -> np.ndarray:
    """Shift the goal against the inferred drift (px/s) by the spring's steady offset.

    A constant drift d displaces the spring's equilibrium by 2ζd/ω; moving the goal
    by the same amount the other way puts the ship back on the goal.
    """
    return goal - drift * (2.0 * zeta / omega)


#: Sub-streams of an agent's SeedSequence for the SCL's noise (the CCL uses the stream itself).
PERCEPTION_STREAM, MOTOR_STREAM = 1, 2
#: Ticks of noise drawn per agent at a time (one call per agent and block, not per tick).
NOISE_BLOCK = 256


class NoiseBank:
    """Per-agent, per-tick random numbers, drawn in blocks from each agent's own stream.

    Agent i's value at tick t is the t-th number of its own generator, whatever the
    batch and whatever the agent did, so runs stay bit-identical alone and in a
    batch. ``kind`` is ``"normal"`` (standard normal, times ``scale``) or
    ``"jitter"`` (a uniform u in [0, 1) per tick, kept as the two events
    u < ``scale``/2 — early — and u >= 1 − ``scale``/2 — late).
    """

    def __init__(
        self, seeds: list[np.random.SeedSequence], stream: int, kind: str, scale: float
    ) -> None:
        self.gens = [
            np.random.Generator(
                np.random.PCG64(np.random.SeedSequence(s.entropy, spawn_key=(*s.spawn_key, stream)))
            )
            for s in seeds
        ]
        self.kind, self.scale = kind, scale
        n = len(seeds)
        # (tick in block, agent): the rows of one tick are contiguous
        self.block = np.empty((NOISE_BLOCK, n))
        self.early = np.empty((NOISE_BLOCK, n), dtype=bool)
        self.late = np.empty((NOISE_BLOCK, n), dtype=bool)

    def refill(self) -> None:
        normal = self.kind == "normal"
        for j, g in enumerate(self.gens):
            self.block[:, j] = g.standard_normal(NOISE_BLOCK) if normal else g.random(NOISE_BLOCK)
        if normal:
            self.block *= self.scale
        else:
            half = 0.5 * self.scale
            np.less(self.block, half, out=self.early)
            np.greater_equal(self.block, 1.0 - half, out=self.late)

    def at(self, t: int) -> np.ndarray:
        """The (N,) numbers of tick t (ticks must be asked for in order, from 0)."""
        i = t % NOISE_BLOCK
        if i == 0:
            self.refill()
        return self.block[i]


class SCL:
    """The sensorimotor layers of N agents; see the module docstring for one tick."""

    def __init__(
        self,
        params: list[ModelParams],
        dt: float,
        steer_speed: float,
        seeds: list[np.random.SeedSequence] | None = None,
    ) -> None:
        p0 = params[0]
        self.n = len(params)
        self.dt = dt
        self.steer = float(steer_speed)
        self.W = p0.window_ticks
        self.n_half = p0.n_half
        self.hyp = np.arange(-p0.n_half, p0.n_half + 1, dtype=np.float64)
        self.n_hyp = self.hyp.size
        self.history = p0.history
        self.evidence_sigma = p0.evidence_sigma
        self.soc_sigma = p0.soc_sigma
        self.prior_weight = p0.prior_weight
        self.drift_q, self.drift_r = p0.drift_q, p0.drift_r
        self.initial_soc = p0.initial_soc
        self.dead_band = p0.dead_band
        self.omega, self.zeta = p0.omega, p0.zeta
        #: px/s of drift per bin (1 bin = 1 px of deviation per window)
        self.bin_speed = 1.0 / (self.W * dt)
        k = np.array([np.nan if p.k is None else p.k for p in params], dtype=np.float64)
        self.dynamic = np.isnan(k)
        self.k_fixed = np.where(self.dynamic, 0.0, k)
        self.any_dynamic = bool(self.dynamic.any())
        self.all_dynamic = bool(self.dynamic.all())
        self._prior_table = self._build_prior_table(p0)
        self._neg_inv2s2 = -1.0 / (2.0 * self.evidence_sigma**2)
        self._smooth_norm = 1.0 + self.n_hyp * belief.SMOOTHING
        self._smooth_floor = belief.SMOOTHING / self._smooth_norm
        # sensorimotor noise (NOTES.md, "Sensorimotor noise"), shared by the batch
        self.perception_sigma = float(p0.perception_noise)
        self.delay = int(p0.motor_delay_ticks)
        self.jitter = float(p0.motor_jitter)
        self.seeds = seeds
        if (self.perception_sigma > 0 or self.jitter > 0) and (
            seeds is None or len(seeds) != self.n
        ):
            raise ValueError("SCL noise needs one agent SeedSequence per agent")

    def _build_prior_table(self, p: ModelParams) -> np.ndarray:
        """The CCL's drift prediction G[class, side] over the hypotheses.

        side 0: drift to the left (negative bins), 2: to the right, 1: direction not
        yet known (both peaks). A colour announces strength, not direction, so the
        side is read from the sign of the current bottom-up error (NOTES.md).
        Class none has no prediction (weight 0); stochastic predicts a flat drift.
        """
        g = np.zeros((5, 3, self.n_hyp))
        g[BIAS_NONE] = 1.0 / self.n_hyp
        g[BIAS_STOCHASTIC] = 1.0 / self.n_hyp
        for cls, frac in BIAS_FRACTION.items():
            c = frac * self.n_half
            right = np.exp(-((self.hyp - c) ** 2) / (2 * p.bias_sigma**2))
            left = right[::-1]
            g[cls, 0] = left / left.sum()
            g[cls, 2] = right / right.sum()
            g[cls, 1] = 0.5 * (g[cls, 0] + g[cls, 2])
        return g

    # ------------------------------------------------------------------ reset
    def reset(self, x: np.ndarray) -> None:
        n = self.n
        self.t = 0
        self.x_ring = np.repeat(np.asarray(x, dtype=np.float64)[:, None], self.W, axis=1)
        self.u_ring = np.zeros((n, self.W), dtype=np.int64)
        self.u_sum = np.zeros(n, dtype=np.int64)
        self.post = np.full((n, self.n_hyp), 1.0 / self.n_hyp)
        self.err_sq = np.zeros((n, self.history))
        self.n_err = 0
        self.ll_soc = np.full(n, self.initial_soc)
        self.k = np.where(self.dynamic, 0.5, self.k_fixed)
        self.free_energy = np.zeros(n)
        self.precision = np.zeros(n)
        self.map_bin = np.zeros(n)
        self.drift_bins = np.zeros(n)  # smoothed drift estimate, px per window
        self.drift_var = 100.0
        self.v_plan = np.zeros(n)
        self.goal_c = np.asarray(x, dtype=np.float64).copy()
        self.error = np.zeros(n)
        self.p_move = np.ones(n)
        self.action = np.zeros(n, dtype=np.int64)
        self.command = self.action
        self.perceived_x = np.asarray(x, dtype=np.float64).copy()
        # noise streams restart with every run, so a run is a function of its seed
        self._pnoise = (
            NoiseBank(self.seeds, PERCEPTION_STREAM, "normal", self.perception_sigma)
            if self.perception_sigma > 0
            else None
        )
        self._mnoise = (
            NoiseBank(self.seeds, MOTOR_STREAM, "jitter", self.jitter) if self.jitter > 0 else None
        )
        # motor commands in flight: the last delay + 2 ticks of commands and whether each
        # (a key change) lands a tick early or late
        L = self.delay + 2
        self._cmd_ring = np.zeros((n, L), dtype=np.int64)
        self._early = np.zeros((n, L), dtype=bool)
        self._late = np.zeros((n, L), dtype=bool)
        self._prev_cmd = np.zeros(n, dtype=np.int64)
        self._alloc_buffers()

    def _alloc_buffers(self) -> None:
        """Per-tick work arrays and 0-d constants, allocated once per run.

        The per-tick path writes its (N, 61) intermediates into these buffers
        (``out=``) and multiplies by 0-d float64 arrays rather than Python floats,
        which NumPy 2 handles faster; every operation and its order are those of the
        plain formulas, so the numbers are bit-identical to them.
        """
        n, h = self.n, self.n_hyp
        self._d = np.empty((n, h))
        self._lik = np.empty((n, h))
        self._pb = np.empty((n, h))
        self._pt = np.empty((n, h))
        self._diff = np.empty((n, h))
        self._tmp = np.empty((n, h))
        self._post_alt = np.empty((n, h))
        # (N,) results that are broadcast over the hypotheses, with their (N, 1) views
        self._err = np.empty(n)
        self._err_col = self._err[:, None]
        self._scale = np.empty(n)
        self._scale_col = self._scale[:, None]
        self._recip = np.empty(n)
        self._recip_col = self._recip[:, None]
        self._k_fixed_col = self.k_fixed[:, None]
        self._c_motor = np.array(self.steer * self.dt)
        self._c_neg_inv2s2 = np.array(self._neg_inv2s2)
        self._c_smooth_norm = np.array(self._smooth_norm)
        self._c_smooth_floor = np.array(self._smooth_floor)
        self._c_smoothing = np.array(belief.SMOOTHING)
        self._c_var_floor = np.array(belief.VAR_FLOOR)
        self._c_lo = np.array(float(-self.n_half))
        self._c_hi = np.array(float(self.n_half))
        self._c_one = np.array(1.0)
        # The eq. 6 kernel is the likelihood of the perceived movement under the
        # prediction, so it includes the agent's own expected sensory noise: m' is the
        # difference of two perceived positions, each with sigma_p (NOTES item 32).
        # With no perceptual noise this is soc_sigma itself.
        kernel_var = self.soc_sigma**2 + 2.0 * self.perception_sigma**2
        self._c_neg_2s2 = np.array(-2.0 * kernel_var)
        self._c_bin_speed = np.array(self.bin_speed)
        self._c_goal_shift = np.array(2.0 * self.zeta / self.omega)
        self._c_v_keep = np.array(1.0 - self.dt * 2.0 * self.zeta * self.omega)
        self._c_v_pull = np.array(self.dt * self.omega * self.omega)
        self._c_dead = np.array(float(self.dead_band))
        self._c_ndead = np.array(-float(self.dead_band))
        self._c_prior_weight = np.array(self.prior_weight)
        self._c_pool = np.array(1.0 / (self.history * self.n_hyp))

    @property
    def drift_estimate(self) -> np.ndarray:
        """The inferred drift in px/s (positive: to the right)."""
        return self.drift_bins * self.bin_speed

    # ------------------------------------------------------------------- tick
    def step(
        self, x: np.ndarray, crashed: np.ndarray, goal: np.ndarray, bias: np.ndarray
    ) -> np.ndarray:
        """One tick for all agents: perceive, infer drift, update LL SoC, choose keys.

        ``x`` is each ship's observed position, ``crashed`` marks ships that were
        just put back after a crash (their window is restarted), ``goal`` is the
        movement goal (absolute x) and ``bias`` the CCL's disturbance class.

        Each line names the formula it computes; the buffers only save allocations.
        """
        sub, mul, add = np.subtract, np.multiply, np.add
        slot = self.t % self.W
        if self._pnoise is not None:
            # 0. perception: the SCL sees its ship's x with Gaussian noise
            x = x + self._pnoise.at(self.t)  # (the bank holds sigma * N(0, 1))
            self.perceived_x = x
        crashed_any = crashed.any()
        if crashed_any:
            self._restart_window(x, crashed)

        # 1. perceived vs intended movement over the window (px = bins)
        m_perceived = x - self.x_ring[:, slot]
        m_motor = self.u_sum * self._c_motor
        err = sub(m_perceived, m_motor, out=self._err)
        np.maximum(err, self._c_lo, out=err)
        np.minimum(err, self._c_hi, out=err)  # clipped to the hypothesis range
        self.error = err

        # 2. bottom-up evidence P-: the likelihood of the error, normalised and
        #    smoothed in one pass, (L/S + s) / (1 + n s) = L / (S (1 + n s)) + s / (1 + n s)
        d = sub(self.hyp, self._err_col, out=self._d)
        mul(d, d, out=d)
        mul(d, self._c_neg_inv2s2, out=d)
        lik = np.exp(d, out=self._lik)
        scale = mul(add.reduce(lik, axis=1), self._c_smooth_norm, out=self._scale)
        np.divide(self._c_one, scale, out=scale)
        p_bottom = mul(lik, self._scale_col, out=self._pb)
        add(p_bottom, self._c_smooth_floor, out=p_bottom)
        post_prev = self.post
        if self.prior_weight > 0 and bias.any():
            # side 0 / 1 / 2 for e < -1 / |e| <= 1 / e > 1 bin (direction from the error)
            side = (err > 1.0).astype(np.int64)
            side += 1
            side -= err < -1.0
            lam = (bias != BIAS_NONE) * self._c_prior_weight
            # P+ = P_{t-1} + lam (G - P_{t-1})
            p_top = sub(self._prior_table[bias, side], post_prev, out=self._pt)
            mul(p_top, lam[:, None], out=p_top)
            add(post_prev, p_top, out=p_top)
        else:
            p_top = post_prev  # no top-down drift prediction: the empirical prior alone

        # 3. free energy (eq. 4), pooled precision (eq. 3), Kalman gain (eq. 2)
        # eq. 4 as the cross-entropy: H(P+) + KL(P+||P-) = -sum P+ ln P-
        tmp = np.log(p_bottom, out=self._tmp)
        mul(p_top, tmp, out=tmp)
        F = np.negative(add.reduce(tmp, axis=1))
        diff = sub(p_bottom, p_top, out=self._diff)
        # eq. 3 pooled over the last `history` error vectors; their mean is 0 because
        # P- and P+ both sum to 1, so the pooled variance is the mean squared error.
        mul(diff, diff, out=tmp)
        self.err_sq[:, self.t % self.history] = add.reduce(tmp, axis=1)
        if self.n_err < self.history:
            self.n_err += 1
        if self.n_err == self.history:
            sq = add.reduce(self.err_sq, axis=1)
            pool = self._c_pool
        else:
            sq = add.reduce(self.err_sq[:, : self.n_err], axis=1)
            pool = 1.0 / (self.n_err * self.n_hyp)
        mul(sq, pool, out=sq)
        np.maximum(sq, self._c_var_floor, out=sq)
        pi = np.log(sq, out=sq)
        np.negative(pi, out=pi)
        if self.all_dynamic:
            # F > 0 (P+ is smoothed) and pi >= 0 (|error| <= 1), so F/(F+pi) lies in [0, 1]
            K = F / (F + pi)
        elif self.any_dynamic:
            K = np.where(self.dynamic, F / (F + pi), self.k_fixed)
        else:
            K = self.k_fixed
        self.free_energy, self.precision, self.k = F, pi, K
        self.p_top, self.p_bottom = p_top, p_bottom

        # 4. posterior (eq. 1) and its MAP decision, smoothed by a scalar Kalman filter
        #    (written into the spare buffer: P_{t-1} may be P+ itself)
        post = mul(
            diff, K[:, None] if K is not self.k_fixed else self._k_fixed_col, out=self._post_alt
        )
        add(p_top, post, out=post)
        add(post, self._c_smoothing, out=post)
        np.divide(self._c_one, add.reduce(post, axis=1), out=self._recip)
        mul(post, self._recip_col, out=post)
        self._post_alt = post_prev
        self.post = post
        self.map_bin = self.hyp[post.argmax(axis=1)]
        # (the filter's variance and gain do not depend on the data: one scalar for all)
        drift_prev = self.drift_bins
        var = self.drift_var + self.drift_q
        gain = var / (var + self.drift_r)
        self.drift_bins = drift_prev + np.array(gain) * (self.map_bin - drift_prev)
        self.drift_var = (1.0 - gain) * var

        # 5. LL SoC (eq. 5-6): perceived vs predicted movement (motor + expected drift);
        #    p = exp(-(d^2) / (2 sigma^2)), written as d^2 / (-2 sigma^2) (the same number)
        dm = sub(m_perceived, add(m_motor, drift_prev))
        mul(dm, dm, out=dm)
        np.divide(dm, self._c_neg_2s2, out=dm)
        p = np.exp(dm, out=dm)
        if crashed_any:
            p = np.where(crashed, 0.0, p)
        self.p_move = p
        ll = self.ll_soc
        self.ll_soc = add(ll, mul(K, sub(p, ll)))

        # 6. motor control: damped spring towards the compensated goal -> key
        goal_c = sub(goal, mul(mul(self.drift_bins, self._c_bin_speed), self._c_goal_shift))
        self.goal_c = goal_c
        v = mul(self.v_plan, self._c_v_keep)
        add(v, mul(sub(goal_c, x), self._c_v_pull), out=v)
        self.v_plan = v
        u = (v > self._c_dead).astype(np.int64)
        u -= v < self._c_ndead
        self.command = u

        # 7. motor execution: the key the engine gets, and the one the SCL expects
        if self.delay or self._mnoise is not None:
            executed, expected = self._execute(u)
        else:
            executed = expected = u

        # 8. remember this tick for the window (the efference copy is the expected key)
        self.u_sum += expected - self.u_ring[:, slot]
        self.u_ring[:, slot] = expected
        self.x_ring[:, slot] = x
        self.action = executed
        self.t += 1
        return executed

    def impose_executed(self, u: np.ndarray, own: np.ndarray) -> None:
        """Replace this tick's executed key by ``u`` (shadow replay of a participant).

        Call right after :meth:`step`. The imposed key becomes the intended movement
        m_I from the next tick on. Where it equals the key the model executed itself
        (``own``), the model's own efference copy stays — under motor jitter that is
        the nominally delayed command, not the executed key — so a shadow of a model
        run with its own parameters reproduces that run exactly.
        """
        slot = (self.t - 1) % self.W  # the slot step() just wrote
        new = np.where(u == own, self.u_ring[:, slot], u)
        self.u_sum += new - self.u_ring[:, slot]
        self.u_ring[:, slot] = new
        self.action = u

    def _execute(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Motor delay and jitter: (key executed this tick, key the SCL expects now).

        A command issued at tick s reaches the key at s + D (D = ``delay``); a key
        *change* lands at s + D - 1 or s + D + 1 instead with probability jitter/2
        each. At tick t the key is the latest command that has landed: the one of
        t - D + 1 if it was early, else that of t - D unless it is late, else that of
        t - D - 1 (which has always landed). A change overtaken by a later one that
        lands first never shows. The SCL's efference copy knows the nominal delay
        (a forward model of its own latency) but not the jitter: it expects the
        command of t - D.
        """
        t, L, D = self.t, self.delay + 2, self.delay
        cmd = self._cmd_ring
        cmd[:, t % L] = u
        s0 = (t - D) % L
        expected = cmd[:, s0].copy()
        if self._mnoise is None:
            return expected, expected
        bank = self._mnoise
        bank.at(t)
        i = t % NOISE_BLOCK
        change = u != self._prev_cmd
        self._prev_cmd = u
        np.logical_and(change, bank.early[i], out=self._early[:, t % L])
        np.logical_and(change, bank.late[i], out=self._late[:, t % L])
        s1, sm = (t - D + 1) % L, (t - D - 1) % L
        executed = expected
        late = self._late[:, s0]
        if late.any():
            executed = np.where(late, cmd[:, sm], executed)
        early = self._early[:, s1]
        if early.any():
            executed = np.where(early, cmd[:, s1], executed)
        return executed, expected

    def _restart_window(self, x: np.ndarray, crashed: np.ndarray) -> None:
        """After a crash the ship was put back: restart its window at the new x."""
        c = crashed[:, None]
        self.x_ring = np.where(c, x[:, None], self.x_ring)
        self.u_ring = np.where(c, 0, self.u_ring)
        self.u_sum = np.where(crashed, 0, self.u_sum)
        self.v_plan = np.where(crashed, 0.0, self.v_plan)
