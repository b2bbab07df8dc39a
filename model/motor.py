"""The SCL's motor stage: commands in flight, with motor delay and jitter (paper §3.2).

Split out of ``model/scl.py``: what happens to a key command between the SCL and the
key is one job (model/NOTES.md, "Sensorimotor noise"; docs/design.md §4.2). The SCL's
forward model knows the nominal delay but not the jitter, so :meth:`MotorQueue.execute`
returns the key executed, the key the efference copy expects, and the intended movement
that went with the latter. The jitter events come from the agent's own
:class:`~soclab.model.noise.NoiseBank` stream, so a run is bit-identical in any batch.
"""

from __future__ import annotations

import numpy as np
from soclab.model.noise import NOISE_BLOCK, NoiseBank


class MotorQueue:
    """The last ``delay`` + 2 ticks of key commands of N agents, and when each lands."""

    def __init__(self, n: int, delay: int, bank: NoiseBank | None) -> None:
        self.delay, self.bank = delay, bank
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
        if np.count_nonzero(change):  # (only a key change can land early or late)
            early_now = np.logical_and(change, bank.early[i], out=self._early[:, slot])
            late_now = np.logical_and(change, bank.late[i], out=self._late[:, slot])
            self._early_any[slot] = bool(np.count_nonzero(early_now))
            self._late_any[slot] = bool(np.count_nonzero(late_now))
        else:
            self._early_any[slot] = self._late_any[slot] = False
        s1, sm = (t - D + 1) % L, (t - D - 1) % L
        executed = expected
        if self._late_any[s0]:
            executed = np.where(self._late[:, s0], cmd[:, sm], executed)
        if self._early_any[s1]:
            executed = np.where(self._early[:, s1], cmd[:, s1], executed)
        return executed, expected, intended_now
