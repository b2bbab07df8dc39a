"""The SCL's sensorimotor noise: per-agent random numbers drawn in blocks (paper §3.2).

Drawing the perception and motor-jitter noise is one job (model/NOTES.md,
"Sensorimotor noise"; docs/design.md §4.2), independent of the SCL's inference. Each
agent draws from its own sub-stream of its SeedSequence, so an agent's run is
bit-identical alone and in any batch (docs/design.md §3).
"""

from __future__ import annotations

import numpy as np
from soclab.common.seeding import stream_seed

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
        self.gens = [np.random.Generator(np.random.PCG64(stream_seed(s, stream))) for s in seeds]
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
