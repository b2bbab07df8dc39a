"""Step 4 of the SCL (model/scl.py): the commanded movement becomes keys.

The commanded movement becomes left / none / right keys, pressed and held as a person
does (model/motor.py, §4: no inertia), then the optional motor delay and jitter; the
movement those keys intend toward the goal goes to the evaluation window (eq. 5–6).
:class:`MotorPlanning` holds these methods of :class:`~soclab.model.scl.SCL`, which
owns the state they read and write.
"""

from __future__ import annotations

import numpy as np


class MotorPlanning:
    """The SCL's motor step; mixed into :class:`~soclab.model.scl.SCL`."""

    # 4 -------------------------------------------------------- plan motor
    def plan_motor(self) -> np.ndarray:
        """Keys for the commanded movement (model/motor.py); then motor delay and jitter."""
        if self.n == 1 and self.key_hold:
            return self._plan_motor_one()
        step = self._c_key_step  # px per tick of a pressed key
        if self.key_hold:
            # the movement still to make: from where the drift alone puts the ship before a
            # key pressed now lands, to where the command leads (goal_c)
            lead = self.goal_c
            lead -= self.x_hat
            lead -= self.drift_hat * self._c_lead_delay
            u = self._keys.plan(self.t, lead, self.drift_hat)
        else:
            u = self._keys.plan(self.v_command, self._c_dt)
        self.command = u
        pressed = u * step
        # the movement this command intends toward the goal, as its keys deliver it: the
        # goal-directed part beyond the command's compensation, plus the pressed key
        intended = self.v_intended - self.v_command
        intended *= self._c_dt
        intended += pressed
        if self.delay or self._mnoise is not None:
            executed, expected, intended = self._execute(u, intended)
        else:
            executed = expected = u
        changes = np.abs(expected - self.efference_key) if self._mnoise is not None else None
        self._window.add(intended, changes)
        self.efference_key = expected
        self.action = executed
        return executed

    def _plan_motor_one(self) -> np.ndarray:
        """:meth:`plan_motor` with held keys for a batch of one, its arithmetic in floats."""
        vc, vi, d = float(self.v_command[0]), float(self.v_intended[0]), float(self.drift_hat[0])
        lead = ((vc - vi) + d) * self.approach_s + float(self.goal[0])  # goal_c
        lead = (lead - float(self.x_hat[0])) - d * self._lead_delay_s
        u = self._keys.plan(self.t, np.array([lead]), self.drift_hat)
        self.command = u
        intended = (vi - vc) * self.dt + int(u[0]) * self._key_step
        if self.delay or self._mnoise is not None:
            executed, expected, i_arr = self._execute(u, np.array([intended]))
            intended = float(i_arr[0])
        else:
            executed = expected = u
        changes = None
        if self._mnoise is not None:
            changes = abs(int(expected[0]) - int(self.efference_key[0]))
        self._window.add_one(intended, changes)
        self.efference_key = expected
        self.action = executed
        return executed

    def impose_executed(self, u: np.ndarray, own: np.ndarray) -> None:
        """Replace this tick's executed key by ``u`` (shadow replay of a participant).

        Call right after :meth:`step`. The imposed key becomes the key the forward
        model believes it pressed. Where it equals the key the model executed
        itself (``own``), the model's own efference copy stays — under motor jitter
        that is the nominally delayed command, not the executed key — so a shadow of
        a model run with its own parameters reproduces that run exactly.
        """
        self.efference_key = np.where(u == own, self.efference_key, u)
        self.action = u

    def _execute(
        self, u: np.ndarray, intended: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor delay and jitter of this tick's command (see :meth:`MotorQueue.execute`)."""
        return self._motor.execute(self.t, u, intended)
