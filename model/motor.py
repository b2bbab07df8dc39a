"""The SCL's motor stage: from a commanded movement to keys, and keys in flight (§3.2, §4).

Two jobs of one stage (model/NOTES.md, "Motor output" and "Sensorimotor noise";
docs/design.md §4.2):

- **choosing keys** for the SCL's commanded movement: :class:`HoldKeys`, a person's
  intermittent presses (a key goes down when the movement still to make exceeds a
  tolerance and stays down until it is made; presses have a minimum duration and a
  correction a refractory period after the previous one), or :class:`PulseKeys`, the
  one-tick pulse-density variant (``ModelParams.key_hold = False``);
- **delivering them**: :class:`MotorQueue`, the motor delay and jitter. The SCL's
  forward model knows the nominal delay but not the jitter, so
  :meth:`MotorQueue.execute` returns the key executed, the key the efference copy
  expects, and the intended movement that went with the latter. The jitter events
  come from the agent's own :class:`~soclab.model.noise.NoiseBank` stream, so a run
  is bit-identical in any batch.
"""

from __future__ import annotations

import numpy as np
from soclab.model.noise import NOISE_BLOCK, NoiseBank
from soclab.model.npfast import count_nonzero

_ZERO = np.array(0.0)


class HoldKeys:
    """A person's key presses for N agents: intermittent, pressed and held (§4: no inertia).

    Each tick :meth:`plan` gets ``lead``, the movement (px) the command still asks for
    beyond where the ship will be when a key pressed now lands (the SCL's command
    equilibrium minus its predicted position, without the keys already in flight, which
    this planner adds). Both decisions reckon with the drift the ship will feel during a
    refractory period. With the key up, a key goes down in the direction of the movement
    once at least ``refractory`` ticks have passed since the last release and the
    movement exceeds ``tol`` both now and after that drift (a drift that carries the
    ship toward its target needs no key). A key that is down stays down for at least
    ``min_press`` ticks and until the movement is made after that drift: under a steady
    drift a press overshoots by what the drift takes back before the next correction can
    start. With ``max_press`` set, a press is one submovement of at most that many
    ticks: it ends then even if the movement is not made, and the rest of the movement
    is a new press after a key-up of ``rekey`` ticks (intermittent control: each
    open-loop segment is planned anew from a fresh sample, its refractory interval
    counted from the previous trigger; ``rekey`` None = the refractory period). It does
    not end where the key-up would lose more to the drift than the next submovement
    wins (a drift as fast as the steering is held against with the key down). The key
    of a tick depends only on the agent's own state.
    """

    def __init__(
        self,
        n: int,
        step: float,
        tol: float,
        min_press: int,
        refractory: int,
        delay: int,
        dt: float,
        max_press: int | None = None,
        rekey: int | None = None,
    ) -> None:
        self.n = n
        self.step, self.tol = np.array(step), np.array(tol)
        self.min_press, self.refractory = min_press, refractory
        #: the longest submovement (ticks), None for none
        self.max_press = max_press
        #: the key-up (ticks) between two submovements of one movement (None: refractory)
        self.rekey = refractory if rekey is None else rekey
        if max_press is not None:
            # a train of submovements and key-ups gains ground against a drift d (px/s, in
            # the key's direction) iff step * max_press + d * dt * (max_press + rekey) > 0
            self._train_gain = step * max_press
            self._train_s = dt * (max_press + self.rekey)
        self.half_min_move = np.array(0.5 * min_press * step)
        # the same constants as Python floats, for a batch of one (:meth:`_decide_one`)
        self._step_f, self._tol_f = float(step), float(tol)
        self._half_f = float(self.half_min_move)
        self._refractory_sf = refractory * dt
        self.refractory_s = np.array(refractory * dt)
        self.delay = delay
        self.key = np.zeros(n, dtype=np.int64)
        #: the first tick at which each agent's key may change again
        self.ready_at = np.zeros(n, dtype=np.int64)
        #: the tick at which each agent's submovement must end (its key goes up)
        self.end_at = np.zeros(n, dtype=np.int64)
        self._next_ready = 0  # the earliest of them (only to skip ticks with nothing to do)
        self.ring = np.zeros((n, max(delay, 1)), dtype=np.int64)  # the last `delay` keys issued
        self.inflight = np.zeros(n, dtype=np.int64)  # their sum: movement still to land
        self._last_change = -(delay + 1)  # the last tick any key changed

    def plan(self, t: int, lead: np.ndarray, drift: np.ndarray) -> np.ndarray:
        """This tick's key (-1, 0, +1) per agent; ``drift`` is the inferred drift (px/s)."""
        key = self.key
        if t >= self._next_ready:
            decide = self._decide_one if self.n == 1 else self._decide
            new = decide(t, key, lead, drift)
            if new is not key:
                self.key = key = new
                self._last_change = t
        if self.delay and t - self._last_change <= self.delay:
            # (otherwise every key in flight equals the current one: nothing to update)
            slot = t % self.delay
            self.inflight += key - self.ring[:, slot]
            self.ring[:, slot] = key
        return key

    def _decide(self, t: int, key: np.ndarray, lead: np.ndarray, drift: np.ndarray) -> np.ndarray:
        """The keys of the agents whose key may change at tick t (the others keep theirs)."""
        e = self.inflight * self.step
        np.subtract(lead, e, out=e)  # the movement still to make once the keys in flight land
        # what remains of it after the drift of one refractory period
        rest = drift * self.refractory_s
        np.subtract(e, rest, out=rest)
        ready = self.ready_at <= t
        down = key != 0
        n_down = count_nonzero(down)
        new = key
        if n_down < self.n:
            # a key goes down when the movement exceeds the tolerance, now and after the
            # drift of a refractory period (a drift that carries the ship there needs no key)
            sign = np.sign(e).astype(np.int64)
            press = e * sign > self.tol
            press &= rest * sign > self.tol
            # and the shortest press lands nearer the target than no press (else a
            # correction overshoots the band it corrects into and calls for the next)
            press &= e * sign > self.half_min_move
            press &= ready
            if n_down:
                press &= ~down
            if count_nonzero(press):
                new = np.where(press, sign, new)
        going_on = None
        if n_down:
            # the movement is made once what remains after the drift of the refractory
            # period does not lie in the key's direction
            release = rest * key <= _ZERO
            if self.max_press is not None:  # the submovement has run its course
                going_on = ~release  # (the movement goes on with the next submovement)
                # it ends only if the next key-up loses less than a submovement wins: a
                # drift as fast as the steering is held against with the key kept down
                ended = self.end_at <= t
                ended &= drift * key * self._train_s + self._train_gain > _ZERO
                release |= ended
            release &= ready
            if n_down < self.n:
                release &= down
            if count_nonzero(release):
                new = np.where(release, 0, new)
        if new is key:  # (some agent was ready: it may change next tick)
            self._next_ready = t + 1
            return key
        changed = new != key
        pressed = new != 0
        wait = np.where(pressed, self.min_press, self.refractory)
        if going_on is not None and self.rekey != self.refractory:
            wait = np.where(going_on & ~pressed, self.rekey, wait)
        wait += t
        self.ready_at = np.where(changed, wait, self.ready_at)
        if self.max_press is not None:
            self.end_at = np.where(changed & pressed, t + self.max_press, self.end_at)
        self._next_ready = max(int(self.ready_at.min()), t + 1)
        return new

    def _decide_one(
        self, t: int, key: np.ndarray, lead: np.ndarray, drift: np.ndarray
    ) -> np.ndarray:
        """:meth:`_decide` for a batch of one, in Python floats (the same IEEE arithmetic,
        without a numpy call per comparison): bit-identical keys, ready and end ticks."""
        k = int(key[0])
        e = float(lead[0]) - int(self.inflight[0]) * self._step_f
        rest = e - float(drift[0]) * self._refractory_sf
        ready = int(self.ready_at[0]) <= t
        new = k
        if ready and k == 0:
            sign = (e > 0.0) - (e < 0.0)
            if e * sign > self._tol_f and rest * sign > self._tol_f and e * sign > self._half_f:
                new = sign
        going_on = False
        if ready and k != 0:
            if rest * k <= 0.0:
                new = 0
            elif (
                self.max_press is not None
                and int(self.end_at[0]) <= t
                and float(drift[0]) * k * self._train_s + self._train_gain > 0.0
            ):
                new, going_on = 0, True
        if new == k:
            self._next_ready = t + 1
            return key
        wait = self.min_press if new != 0 else (self.rekey if going_on else self.refractory)
        self.ready_at[0] = t + wait
        if self.max_press is not None and new != 0:
            self.end_at[0] = t + self.max_press
        self._next_ready = max(int(self.ready_at[0]), t + 1)
        return np.array([new], dtype=np.int64)

    def restart(self, mask: np.ndarray) -> None:
        """Nothing: a press in progress continues after the ship is put back."""


class PulseKeys:
    """One-tick keys by pulse-density modulation (the fast variant, ``key_hold = False``).

    Each tick the key that keeps the keys' cumulative movement nearest to the commanded
    one: the residual (commanded minus pressed movement) stays within half a key-tick,
    so the mean movement is exact and keys change up to every tick.
    """

    def __init__(self, n: int, step: float, bounded: bool) -> None:
        self.step, self.bounded = np.array(step), bounded
        self._half, self._neg_half = np.array(0.5 * step), np.array(-0.5 * step)
        self.acc = np.zeros(n)

    def plan(self, v_command: np.ndarray, dt: np.ndarray) -> np.ndarray:
        step = self.step
        acc = v_command * dt
        acc += self.acc
        u = np.subtract(acc >= self._half, acc <= self._neg_half, dtype=np.int64)
        acc -= u * step
        # (with commands up to one key-tick per tick the residual stays within half a
        # key-tick; only a level whose steering is slower than the hypotheses needs a clip)
        self.acc = acc if self.bounded else np.minimum(np.maximum(acc, -step), step)
        return u

    def restart(self, mask: np.ndarray) -> None:
        """Forget the residual of the agents in ``mask`` (the ship was put back)."""
        self.acc = np.where(mask, 0.0, self.acc)


class MotorQueue:
    """The last ``delay`` + 2 ticks of key commands of N agents, and when each lands."""

    def __init__(self, n: int, delay: int, bank: NoiseBank | None) -> None:
        self.n, self.delay, self.bank = n, delay, bank
        # the commands in flight (with the intended movement that goes with each) and
        # whether each (a key change) lands early or late
        L = delay + 2
        self.cmd = np.zeros((n, L), dtype=np.int64)
        self.intended = np.zeros((n, L))
        self._early = np.zeros((n, L), dtype=bool)
        self._late = np.zeros((n, L), dtype=bool)
        # whether any agent's command of each slot lands early / late; a slot's columns
        # above are written (and read) only when its flag is set
        self._early_any = [False] * L
        self._late_any = [False] * L
        self._prev_cmd = np.zeros(n, dtype=np.int64)

    def execute(
        self, t: int, u: np.ndarray, intended: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor delay and jitter: (key executed now, key the SCL expects now, its intention).

        A command issued at tick s reaches the key at s + D (D = ``delay``); a key
        *change* lands at s + D - 1 or s + D + 1 instead with probability jitter/2
        each. At tick t the key is the latest command that has landed: the one of
        t - D + 1 if it was early, else that of t - D unless it is late, else that of
        t - D - 1 (which has always landed). A change overtaken by a later one that
        lands first never shows. The SCL's efference copy knows the nominal delay
        (a forward model of its own latency) but not the jitter: it expects the
        command of t - D, with the intended movement that went with it.
        """
        if self.n == 1:
            return self._execute_one(t, u, intended)
        L, D = self.delay + 2, self.delay
        cmd = self.cmd
        cmd[:, t % L] = u
        self.intended[:, t % L] = intended
        s0 = (t - D) % L
        expected = cmd[:, s0].copy()
        intended_now = self.intended[:, s0].copy()
        if self.bank is None:
            return expected, expected, intended_now
        bank = self.bank
        bank.at(t)
        i = t % NOISE_BLOCK
        change = u != self._prev_cmd
        self._prev_cmd = u
        slot = t % L
        if count_nonzero(change):  # (only a key change can land early or late)
            early_now = np.logical_and(change, bank.early[i], out=self._early[:, slot])
            late_now = np.logical_and(change, bank.late[i], out=self._late[:, slot])
            self._early_any[slot] = bool(count_nonzero(early_now))
            self._late_any[slot] = bool(count_nonzero(late_now))
        else:
            self._early_any[slot] = self._late_any[slot] = False
        s1, sm = (t - D + 1) % L, (t - D - 1) % L
        executed = expected
        if self._late_any[s0]:
            executed = np.where(self._late[:, s0], cmd[:, sm], executed)
        if self._early_any[s1]:
            executed = np.where(self._early[:, s1], cmd[:, s1], executed)
        return executed, expected, intended_now

    def _execute_one(
        self, t: int, u: np.ndarray, intended: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`execute` for a batch of one, by element (no numpy call per test):
        the same slots, flags and keys."""
        L, D = self.delay + 2, self.delay
        slot, s0 = t % L, (t - D) % L
        cmd = self.cmd
        cmd[0, slot] = u[0]
        self.intended[0, slot] = intended[0]
        expected = cmd[:, s0].copy()
        intended_now = self.intended[:, s0].copy()
        if self.bank is None:
            return expected, expected, intended_now
        bank = self.bank
        bank.at(t)
        i = t % NOISE_BLOCK
        change = u[0] != self._prev_cmd[0]
        self._prev_cmd = u
        if change:  # (only a key change can land early or late)
            early, late = bool(bank.early[i, 0]), bool(bank.late[i, 0])
            self._early[0, slot], self._late[0, slot] = early, late
            self._early_any[slot], self._late_any[slot] = early, late
        else:
            self._early_any[slot] = self._late_any[slot] = False
        s1, sm = (t - D + 1) % L, (t - D - 1) % L
        executed = expected
        if self._late_any[s0]:
            executed = cmd[:, sm].copy()
        if self._early_any[s1]:
            executed = cmd[:, s1].copy()
        return executed, expected, intended_now
