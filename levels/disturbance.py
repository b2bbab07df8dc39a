"""The seeded disturbances a ship meets: drift segments and input-noise modifiers.

Drawing each ship's disturbance from its own seed is one job, done once per ship at
:meth:`~soclab.levels.engine.Engine.reset`; the engine's step only looks the results up
(docs/design.md §3). Each draw comes from a fixed child stream of the ship's
SeedSequence (:func:`common.seeding.stream_seed`), so a ship meets the same drift and
the same input noise alone or in a batch, and a replay from level + seed + inputs
meets them again (docs/design.md §2, §3, §7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from soclab.common.seeding import stream_seed
from soclab.levels.level import Level

#: Spawn-key suffixes of a run seed's engine streams: drift segments (0, the key of a
#: first spawned child) and stochastic input noise. The agent uses 0x50C.
DRIFT_STREAM = 0
NOISE_STREAM = 0x1A0


def noise_modifiers(
    rng: np.random.Generator, n_ticks: int, sd: float, tau: float, dt: float
) -> np.ndarray:
    """One ship's stochastic steering modifiers m(t) = max(0, 1 + e(t)) for n_ticks.

    e is a stationary AR(1) (a sampled Ornstein-Uhlenbeck process) with SD ``sd``
    and correlation time ``tau`` s: e(0) ~ N(0, sd²) and
    e(t) = a·e(t-1) + sqrt(1 - a²)·sd·z(t), a = exp(-dt/tau) (a = 0 for tau = 0,
    independent noise every tick). Correlated noise is what a player can feel: at
    60 Hz independent draws average out within a few ticks. All draws come from
    ``rng`` in one call, so a ship's modifiers do not depend on its batch.
    """
    # Imported here: scipy.signal costs about a second of start-up, which every `play`
    # would pay although only a level with stochastic input noise needs the filter.
    from scipy.signal import lfilter

    z = rng.standard_normal(n_ticks)
    a = math.exp(-dt / tau) if tau > 0 else 0.0
    b = float(np.sqrt(1.0 - a * a))
    e = np.empty(n_ticks)
    e[0] = sd * z[0]
    if n_ticks > 1:
        # the recursion as a first-order IIR filter, started from e(0)
        e[1:], _ = lfilter([b * sd], [1.0, -a], z[1:], zi=[a * e[0]])
    return np.maximum(0.0, 1.0 + e)


def drift_tables(
    level: Level, seeds: Sequence[np.random.SeedSequence]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ship, the drift as a piecewise-constant function of y: (bounds, values, zones).

    Row i holds ship i's piece boundaries (padded with +inf), drift value (px/s) and
    zone index (-1: none) per piece. Uniform zones are the same for all ships;
    stochastic zones are split into segments drawn from each ship's own generator
    (its ``DRIFT_STREAM``).
    """
    n = len(seeds)
    per_ship: list[tuple[list[float], list[float], list[int]]] = []
    for seed in seeds:
        rng = np.random.Generator(np.random.PCG64(stream_seed(seed, DRIFT_STREAM)))
        bounds, values, zone_ids = [-np.inf], [0.0], [-1]
        for zi, z in enumerate(level.drift):
            if z.kind == "uniform":
                bounds.append(z.y0)
                values.append(z.direction * z.strength_min)
                zone_ids.append(zi)
            else:
                y = z.y0
                while y < z.y1:
                    bounds.append(y)
                    sign = 1.0 if rng.random() < 0.5 else -1.0
                    values.append(sign * rng.uniform(z.strength_min, z.strength_max))
                    zone_ids.append(zi)
                    y += rng.uniform(z.segment_min, z.segment_max)
            bounds.append(z.y1)
            values.append(0.0)
            zone_ids.append(-1)
        # Drop zero-length pieces created by adjacent zones.
        keep = [k for k in range(len(bounds)) if k + 1 == len(bounds) or bounds[k + 1] > bounds[k]]
        per_ship.append(
            ([bounds[k] for k in keep], [values[k] for k in keep], [zone_ids[k] for k in keep])
        )
    width = max(len(b) for b, _, _ in per_ship) + 1
    bounds_t = np.full((n, width), np.inf)
    values_t = np.zeros((n, width))
    zones_t = np.full((n, width), -1, dtype=np.int64)
    for i, (b, v, zid) in enumerate(per_ship):
        bounds_t[i, : len(b)] = b
        values_t[i, : len(v)] = v
        zones_t[i, : len(zid)] = zid
    return bounds_t, values_t, zones_t


def input_noise_table(
    level: Level, seeds: Sequence[np.random.SeedSequence], n_ticks: int, sd: float, dt: float
) -> np.ndarray:
    """The stochastic steering modifiers m(t) of every ship, (n_ticks, ships).

    One row per tick, contiguous for the step's look-up; ship i's column comes from its
    own ``NOISE_STREAM`` (:func:`noise_modifiers`).
    """
    cols = [
        noise_modifiers(
            np.random.Generator(np.random.PCG64(stream_seed(seed, NOISE_STREAM))),
            n_ticks,
            sd,
            level.input_noise_tau,
            dt,
        )
        for seed in seeds
    ]
    return np.ascontiguousarray(np.stack(cols, axis=1))
