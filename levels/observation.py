"""What one engine tick returns: the step's outcome for logging and what an agent sees.

Both are plain per-ship arrays (a participant is a batch of one); the engine
(:mod:`levels.engine`) fills them, agents read :class:`Observation`, the recorder
turns :class:`StepResult` into frame rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StepResult:
    """What one tick did, per ship; everything here is for logging and events.

    ``drift`` is the applied drift in px/s — agents must not read it.
    ``probe`` is the index of the probe that fell due this tick, or -1.
    ``zone`` is the drift zone the ship is in after the tick (-1: none).
    The per-tick fields are named as the frame table's columns (``input``, ``crash``),
    so that a step becomes a database row without renaming.
    """

    tick: int
    t: float
    x: np.ndarray
    y: np.ndarray
    input: np.ndarray
    drift: np.ndarray
    crash: np.ndarray
    suspended: np.ndarray
    probe: np.ndarray
    zone: np.ndarray
    zone_changed: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray

    def events(self, i: int = 0) -> list[dict]:
        """The tick's events for ship i, as small dicts (crash, probe, zone change)."""
        out: list[dict] = []
        if self.crash[i]:
            out.append({"kind": "crash", "x": float(self.x[i]), "y": float(self.y[i])})
        if self.probe[i] >= 0:
            out.append({"kind": "probe_due", "probe": int(self.probe[i])})
        if self.zone_changed[i]:
            out.append({"kind": "zone", "zone": int(self.zone[i])})
        if self.terminated[i]:
            out.append({"kind": "level_end"})
        if self.truncated[i]:
            out.append({"kind": "time_limit"})
        return out


@dataclass
class Observation:
    """What an agent can see, per ship, relative to its own position.

    ``rows_dy`` are the sampled heights relative to the ship (negative: above it).
    Wall entries are the wall's x minus the ship's x at those rows; rows past the
    level end repeat the last wall. ``obstacles`` is (n, M, 3) of (dx, dy, r) with
    ``obstacle_mask`` marking real entries and ``obstacle_id`` their level index.
    ``marker`` is the marker colour code (levels.level.MARKER_CODES) painted on the
    walls at each row; unmarked zones read 0, as they look like no zone at all.
    """

    tick: int
    x: np.ndarray
    y: np.ndarray
    rows_dy: np.ndarray
    wall_left: np.ndarray
    wall_right: np.ndarray
    obstacles: np.ndarray
    obstacle_mask: np.ndarray
    obstacle_id: np.ndarray
    marker: np.ndarray
    suspended: np.ndarray
