"""A scripted look-ahead steerer: the simulated participant of the app and tests.

It sees what any agent sees (an :class:`~levels.observation.Observation`), picks the
lateral position with the most clearance over the next ``lookahead`` px, and
steers toward it with a dead band. It knows nothing of the drift; feedback
alone compensates it, which is why it shows the paper levels are playable and
why it is a fair stand-in for a person when rehearsing a session.

``reaction_ticks`` delays what it sees (a person reacts after ~200-300 ms) and
``noise`` occasionally flips its decision, both drawn from an explicit seed, so
``--agent bot`` produces human-like, reproducible input.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from soclab.levels.observation import Observation


class LookAheadBot:
    """Vectorised over a batch; ``act(obs)`` returns inputs in {-1, 0, +1}."""

    def __init__(
        self,
        n: int = 1,
        *,
        lookahead: float = 260.0,
        dead_band: float = 4.0,
        reaction_ticks: int = 0,
        noise: float = 0.0,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        self.n = n
        self.lookahead = lookahead
        self.dead_band = dead_band
        self.reaction_ticks = reaction_ticks
        self.noise = noise
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self._seen: deque[np.ndarray] = deque(maxlen=reaction_ticks + 1)
        self._last: np.ndarray | None = None
        self.candidates = np.arange(-300.0, 301.0, 6.0)  # lateral offsets from the ship

    def target(self, obs: Observation) -> np.ndarray:
        """The absolute x with the best clearance ahead, per ship."""
        c = self.candidates[None, :]  # (1, C) offsets relative to the ship
        ahead = (obs.rows_dy >= -10) & (obs.rows_dy <= self.lookahead)
        wl = obs.wall_left[:, ahead]  # (n, R)
        wr = obs.wall_right[:, ahead]
        half_w = 9.0
        # Clearance to the walls over the look-ahead rows, for every candidate.
        clear = np.minimum(
            (c[:, :, None] - half_w) - wl[:, None, :], wr[:, None, :] - (c[:, :, None] + half_w)
        ).min(axis=2)
        ob = obs.obstacles
        relevant = obs.obstacle_mask & (ob[:, :, 1] > -25) & (ob[:, :, 1] < self.lookahead)
        if relevant.any():
            lateral = np.abs(c[:, :, None] - ob[:, None, :, 0]) - ob[:, None, :, 2] - half_w
            lateral = np.where(relevant[:, None, :], lateral, np.inf)
            clear = np.minimum(clear, lateral.min(axis=2))
        # Prefer staying with the previous target: without this hysteresis a
        # symmetric obstacle makes the choice flip between sides every tick.
        previous = obs.x if self._last is None else self._last
        drift_from_plan = np.abs(obs.x[:, None] + c - previous[:, None])
        score = np.minimum(clear, 60.0) - 0.05 * drift_from_plan - 0.01 * np.abs(c)
        best = np.argmax(score, axis=1)
        self._last = obs.x + self.candidates[best]
        return self._last

    def act(self, obs: Observation) -> np.ndarray:
        """Steering input for this tick, from what was seen ``reaction_ticks`` ago."""
        self._seen.append(self.target(obs))
        offset = self._seen[0] - obs.x
        u = np.where(offset > self.dead_band, 1, np.where(offset < -self.dead_band, -1, 0))
        if self.noise > 0:
            flip = self.rng.random(self.n) < self.noise
            u = np.where(flip, self.rng.integers(-1, 2, self.n), u)
        return u.astype(np.int64)
