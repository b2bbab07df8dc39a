"""What a level is once parsed: frozen dataclasses, marker colours, defaults, the hash.

:mod:`soclab.levels.format` reads and validates a level file into a :class:`Level`;
everything downstream (engine, renderer, model, recorder) uses only this module's types.

The *content hash* is a SHA-256 over a canonical JSON form of the parsed level, so
comments and formatting do not change it but any change to what is played does.
Every run stores it, which is what lets a replay prove it met the same world
(docs/design.md §6).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Marker colours a drift zone may carry, with their meaning (docs/design.md §1) and RGB.
MARKERS: dict[str, tuple[int, int, int]] = {
    "yellow": (248, 252, 3),  # weak
    "orange": (252, 177, 3),  # medium
    "red": (252, 82, 3),  # strong
    "purple": (160, 32, 200),  # stochastic
}
#: Integer code of each marker in observations; 0 is "no visible marker".
MARKER_CODES: dict[str | None, int] = {None: 0, "yellow": 1, "orange": 2, "red": 3, "purple": 4}
MARKER_NAMES: tuple[str | None, ...] = (None, "yellow", "orange", "red", "purple")

DEFAULTS: dict[str, float] = {
    "width": 800.0,
    "descent_speed": 180.0,
    "steer_speed": 120.0,
    "fov": 320.0,
    "view_above": 60.0,
    "start_x": 400.0,
    "start_y": 60.0,
    "hull_width": 18.0,
    "hull_height": 30.0,
    "suspend_after_crash": 100.0,
}

#: The longest a level may take from start to end at its descent speed (20 min): a
#: longer one is a unit mistake (px per frame read as px per second takes 60 times as
#: long) or a level no session could hold. The time limit is bounded to match.
MAX_DURATION_S = 1200.0
MAX_TIME_LIMIT_S = 1.5 * MAX_DURATION_S + 5.0
#: A time limit shorter than this ends a run before anybody could act.
MIN_TIME_LIMIT_S = 1.0

#: Bounds of what can be played (docs/design.md §1, "Playable levels"). Beyond them a
#: value is a typo or a unit mistake, and the engine's arithmetic (positions, the
#: observation rows, the drift tables) would overflow, produce NaN or never finish.
LIMITS: dict[str, float] = {
    "width": 10_000.0,  # px, the field
    "length": 1_000_000.0,  # px
    "speed": 5_000.0,  # px/s: descent, steering and drift strength
    "fov": 4_000.0,  # px ahead (and view_above)
    "hull": 1_000.0,  # px, hull width and height
    "noise_sd": 2.0,  # SD of the multiplicative steering modifier
    "noise_factor": 10.0,  # a deterministic steering modifier
    "noise_tau": 60.0,  # s, correlation time of the stochastic modifier
    "segment_min": 1.0,  # px, the shortest stochastic drift segment
}
#: Counts a level may hold: more is no experiment, and would slow every tick.
MAX_COUNTS: dict[str, int] = {
    "wall_points": 10_000,  # per wall
    "obstacles": 2_000,
    "drift": 1_000,
    "drift_segments": 100_000,  # stochastic segments at their shortest, all zones together
    "noise_segments": 10_000,
    "probes": 1_000,
}


@dataclass(frozen=True)
class DriftZone:
    """A band [y0, y1) of lateral drift; strengths in px/s.

    ``direction`` is +1 (right) or -1 (left) for uniform zones and 0 for
    stochastic ones, whose segments draw direction and a strength in
    [strength_min, strength_max] from the run's seed.
    """

    y0: float
    y1: float
    kind: str  # "uniform" | "stochastic"
    direction: int
    strength_min: float
    strength_max: float
    marker: str | None
    segment_min: float = 40.0
    segment_max: float = 200.0


@dataclass(frozen=True)
class Obstacle:
    x: float
    y: float
    r: float


@dataclass(frozen=True)
class Probe:
    y: float
    name: str


#: Stochastic input-noise presets: the SD of the multiplicative steering modifier
#: (docs/design.md §1, input noise). "weak" matches the spread of the COMPAS levels'
#: modifiers (uniform 0.85..1.15, SD 0.087); "strong" is three times that.
NOISE_PRESETS: dict[str, float] = {"none": 0.0, "weak": 0.1, "strong": 0.3}
#: Default correlation time (s) of the stochastic modifier; about one COMPAS segment
#: (10..100 px, ~55 px at 180 px/s).
NOISE_TAU_DEFAULT = 0.25


def noise_label(sd: float) -> str:
    """The preset name of a noise SD ("none", "weak", "strong") or "SD <sd>"."""
    for name, value in NOISE_PRESETS.items():
        if sd == value:
            return name
    return f"SD {sd:g}"


@dataclass(frozen=True)
class Level:
    """One parsed, validated level. Arrays are read-only copies."""

    id: str
    version: int
    title: str
    description: str
    length: float
    time_limit: float
    width: float
    descent_speed: float
    steer_speed: float
    fov: float
    view_above: float
    start_x: float
    start_y: float
    hull_width: float
    hull_height: float
    suspend_after_crash: float
    left_wall: np.ndarray  # (N, 2) x, y with y non-decreasing
    right_wall: np.ndarray
    obstacles: tuple[Obstacle, ...]
    drift: tuple[DriftZone, ...]
    input_noise_enabled: bool
    input_noise: np.ndarray  # (M, 2) y, modifier; piecewise constant from each y on
    probes: tuple[Probe, ...]
    aliases: tuple[str, ...] = ()
    source: str = ""
    #: Stochastic input noise: SD and correlation time (s) of a per-tick AR(1)
    #: modifier drawn from the run seed (0 = none); applies when input noise is enabled.
    input_noise_sd: float = 0.0
    input_noise_tau: float = NOISE_TAU_DEFAULT
    _hash: str = field(default="", compare=False, repr=False)

    @property
    def content_hash(self) -> str:
        """SHA-256 of the canonical content: identifies exactly what was played."""
        return self._hash

    def canonical(self) -> dict[str, Any]:
        """The level as plain data, in a fixed order; the hash is taken over this."""
        noise: dict[str, Any] = {
            "enabled": self.input_noise_enabled,
            "segments": self.input_noise.tolist(),
        }
        if self.input_noise_sd > 0:
            # Only levels with stochastic noise carry these keys, so a level without
            # it keeps one content hash whether or not the engine can draw such noise.
            noise["sd"] = self.input_noise_sd
            noise["tau"] = self.input_noise_tau
        return {
            "id": self.id,
            "version": self.version,
            "length": self.length,
            "time_limit": self.time_limit,
            "width": self.width,
            "descent_speed": self.descent_speed,
            "steer_speed": self.steer_speed,
            "fov": self.fov,
            "view_above": self.view_above,
            "start_x": self.start_x,
            "start_y": self.start_y,
            "hull": [self.hull_width, self.hull_height],
            "suspend_after_crash": self.suspend_after_crash,
            "left_wall": self.left_wall.tolist(),
            "right_wall": self.right_wall.tolist(),
            "obstacles": [[o.x, o.y, o.r] for o in self.obstacles],
            "drift": [
                [
                    z.y0,
                    z.y1,
                    z.kind,
                    z.direction,
                    z.strength_min,
                    z.strength_max,
                    z.marker,
                    z.segment_min,
                    z.segment_max,
                ]
                for z in self.drift
            ],
            "input_noise": noise,
            "probes": [[p.y, p.name] for p in self.probes],
        }

    @property
    def duration(self) -> float:
        """Seconds from start to end at the level's descent speed."""
        return (self.length - self.start_y) / self.descent_speed


def content_hash(canonical: Mapping[str, Any]) -> str:
    """Hash the canonical form; floats are written by ``repr`` so equal levels agree."""
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def wall_x(wall: np.ndarray, y: np.ndarray | float) -> np.ndarray:
    """The wall's x at y (on a horizontal step, the value after the step)."""
    ys, xs = wall[:, 1], wall[:, 0]
    # np.interp needs increasing xp; for repeated y (horizontal steps) it takes
    # the last point, i.e. the wall below the step, which is what a ship meets.
    return np.interp(y, ys, xs)
