"""The SCL's evaluation of control: LL SoC, one evaluation window at a time (paper §3.2, eq. 5–6).

A window holds what the ship did since it started — the perceived x at its start, the
movement intended toward the current goal since then (as the keys deliver it) and the
key changes of the efference copy — for W ticks. When it is complete, eq. 6 gives the
likelihood of the perceived movement under the intended one and eq. 5 integrates it
into LL SoC with the layer's K; then a new window starts (consecutive windows share no
evidence). A new goal restarts the window without an update (movement toward an earlier
goal is no evidence about reaching this one); a crash is evidence at once (p = 0).
Choices and their reasons: model/NOTES.md, "LL SoC, eq. 5–6". All state is (N,), elementwise.
"""

from __future__ import annotations

import numpy as np
from soclab.model.movement import ll_soc_likelihood, ll_soc_update
from soclab.model.npfast import count_nonzero


def kernel_variance(
    soc_sigma: float, perception_sigma: float, press_tolerance: float | None
) -> float:
    """Eq. 6's σ² without the key-timing term: the mismatch expected when all goes as intended.

    The precision of a movement perceived over the window (``soc_sigma``), the noise of
    m′ (the difference of two perceived positions) and, for held keys, the deviation the
    motor tolerates before it corrects (about uniform within ±tolerance at each end).
    """
    tolerated = 0.0 if press_tolerance is None else 2.0 * press_tolerance**2 / 3.0
    return soc_sigma**2 + 2.0 * perception_sigma**2 + tolerated


class ControlWindow:
    """The evaluation windows of N agents and the LL SoC they update."""

    def __init__(self, n: int, ticks: int, kernel_var: float, change_var: float) -> None:
        self.n, self.W = n, ticks
        self._sigma = float(np.sqrt(kernel_var))
        self._kernel_var, self._change_var = np.array(kernel_var), np.array(change_var)
        self.timing_noise = change_var > 0

    def reset(self, x: np.ndarray, initial_soc: float) -> None:
        self.x_start = x.copy()
        self.i_sum = np.zeros(self.n)  # movement intended since the window started (px)
        self.n_changes = np.zeros(self.n, dtype=np.int64)  # key changes since (efference)
        self.age = np.zeros(self.n, dtype=np.int64)  # ticks since
        self.goal = x.copy()
        self.ll_soc = np.full(self.n, initial_soc)
        self.p_move = np.ones(self.n)

    def add(self, intended: np.ndarray, changes: np.ndarray | None) -> None:
        """One tick of intended movement (px) and, with timing noise, of key changes."""
        self.i_sum += intended
        self.age += 1
        if changes is not None:
            self.n_changes += changes

    def add_one(self, intended: float, changes: int | None) -> None:
        """:meth:`add` for a batch of one (element updates, no numpy call)."""
        self.i_sum[0] += intended
        self.age[0] += 1
        if changes is not None:
            self.n_changes[0] += changes

    def evaluate(
        self,
        perceived_x: np.ndarray,
        goal: np.ndarray,
        k: np.ndarray,
        key_step: np.ndarray,
        crashed: np.ndarray | None,
    ) -> None:
        """Restart on a new goal; eq. 6 and eq. 5 for every complete window (or crash)."""
        if self.n == 1 and crashed is None:
            # a batch of one on the usual tick, in Python floats (the same comparisons)
            if abs(float(goal[0]) - float(self.goal[0])) > float(key_step):
                self.restart(perceived_x, np.ones(1, dtype=bool))
            self.goal = goal
            if int(self.age[0]) < self.W:
                return
            self._complete(perceived_x, k, np.ones(1, dtype=bool), None)
            return
        jump = goal - self.goal
        new_goal = np.abs(jump, out=jump) > key_step
        if count_nonzero(new_goal):
            self.restart(perceived_x, new_goal)
        self.goal = goal
        due = self.age >= self.W
        if crashed is not None:
            due |= crashed
        if not count_nonzero(due):
            return
        self._complete(perceived_x, k, due, crashed)

    def _complete(
        self, perceived_x: np.ndarray, k: np.ndarray, due: np.ndarray, crashed: np.ndarray | None
    ) -> None:
        """Eq. 6 and eq. 5 for the agents whose window is ``due``, then new windows."""
        m_perceived = perceived_x - self.x_start
        sigma = self._sigma
        if self.timing_noise:
            # the agent's own motor timing noise: each key change in the window lands a
            # tick early or late with probability `jitter`, one key-tick of movement
            sigma = self.n_changes * self._change_var
            sigma += self._kernel_var
            np.sqrt(sigma, out=sigma)
        p = ll_soc_likelihood(m_perceived, self.i_sum, sigma)  # eq. 6
        if crashed is not None:
            p = np.where(crashed, 0.0, p)  # a crash is a movement nobody intended
        ll = ll_soc_update(self.ll_soc, k, p)  # eq. 5
        if count_nonzero(due) == self.n:
            self.p_move, self.ll_soc = p, ll
        else:
            self.p_move = np.where(due, p, self.p_move)
            self.ll_soc = np.where(due, ll, self.ll_soc)
        self.restart(perceived_x, due)

    def restart(self, x: np.ndarray, mask: np.ndarray) -> None:
        """Start a new window at x for the agents in ``mask``."""
        if count_nonzero(mask) == self.n:
            self.x_start = x.copy()
            self.i_sum = np.zeros(self.n)
            self.n_changes = np.zeros(self.n, dtype=np.int64)
            self.age = np.zeros(self.n, dtype=np.int64)
            return
        self.x_start = np.where(mask, x, self.x_start)
        self.i_sum = np.where(mask, 0.0, self.i_sum)
        self.n_changes = np.where(mask, 0, self.n_changes)
        self.age = np.where(mask, 0, self.age)
