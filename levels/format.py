"""The level file format: parse, validate and hash a Moonlander level.

A level is a human-editable TOML file (see ``levels/bundled/example_annotated.toml``
for every field with a comment). Parsing turns it into a frozen :class:`Level`;
anything wrong raises :class:`~levels.errors.BadInput` with a message that names
the file, the field and the offending value, because an experimenter editing a
level needs to know exactly what to fix.

The *content hash* is a SHA-256 over a canonical JSON form of the parsed level, so
comments and formatting do not change it but any change to what is played does.
Every run stores it, which is what lets a replay prove it met the same world.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from soclab.common.errors import BadInput

#: Marker colours a drift zone may carry, with their meaning (SPEC §1) and RGB.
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


_ID_RE = re.compile(r"^[a-z0-9][a-z0-9_\-]{0,63}$")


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
            # Only levels with stochastic noise carry these keys, so the hash of every
            # level without it is what it was before stochastic noise existed.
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


class _Fields:
    """Typed access to a TOML table that names file and field in every error."""

    def __init__(self, source: str, table: Mapping[str, Any], prefix: str) -> None:
        self.source = source
        self.table = table
        self.prefix = prefix

    def where(self, key: str) -> str:
        return f"{self.prefix}{key}" if self.prefix else key

    def fail(self, key: str, problem: str) -> BadInput:
        return BadInput(f"{self.source}: field '{self.where(key)}': {problem}")

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        minimum: float | None = None,
        positive: bool = False,
    ) -> float:
        if key not in self.table:
            if default is None:
                raise self.fail(key, "missing (required)")
            return float(default)
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be > 0, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be >= {minimum:g}, got {value:g}")
        return value

    def string(self, key: str, default: str | None = None) -> str:
        if key not in self.table:
            if default is None:
                raise self.fail(key, "missing (required)")
            return default
        value = self.table[key]
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {value!r}")
        return value

    def integer(self, key: str, default: int | None = None) -> int:
        value = self.number(key, default)
        if value != int(value):
            raise self.fail(key, f"expected a whole number, got {value!r}")
        return int(value)

    def boolean(self, key: str, default: bool) -> bool:
        value = self.table.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {value!r}")
        return value

    def table_list(self, key: str) -> list[Mapping[str, Any]]:
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, "expected an array of tables ([[...]] entries)")
        return value

    def points(self, key: str) -> np.ndarray:
        if key not in self.table:
            raise self.fail(key, "missing (required)")
        value = self.table[key]
        ok = isinstance(value, list) and len(value) >= 2
        ok = ok and all(
            isinstance(p, list)
            and len(p) == 2
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
            for p in value
        )
        if not ok:
            raise self.fail(
                key, f"expected a list of at least two [x, y] points, got {value!r:.80}"
            )
        return np.array(value, dtype=float)


def parse_level(data: Mapping[str, Any], source: str = "<level>") -> Level:
    """Validate parsed TOML data and build a :class:`Level`.

    Raises BadInput naming ``source``, the field and the value for the first problem.
    """
    top = _Fields(source, data, "")
    for section in ("level", "walls"):
        if not isinstance(data.get(section), dict):
            raise top.fail(section, "missing table [" + section + "]")
    meta = _Fields(source, data["level"], "level.")
    ship = _Fields(source, data.get("ship", {}), "ship.")
    walls = _Fields(source, data["walls"], "walls.")

    level_id = meta.string("id")
    if not _ID_RE.fullmatch(level_id):
        raise meta.fail("id", f"must be lower-case letters, digits, '_' or '-', got {level_id!r}")
    aliases = data["level"].get("aliases", [])
    if not isinstance(aliases, list) or not all(isinstance(a, str) for a in aliases):
        raise meta.fail("aliases", f"expected a list of strings, got {aliases!r}")

    width = meta.number("width", DEFAULTS["width"], positive=True)
    length = meta.number("length", positive=True)
    descent = ship.number("descent_speed", DEFAULTS["descent_speed"], positive=True)
    start_y = ship.number("start_y", DEFAULTS["start_y"], minimum=0)
    if start_y >= length:
        raise ship.fail("start_y", f"must lie before the level end {length:g}, got {start_y:g}")
    default_limit = 1.5 * (length - start_y) / descent + 5.0
    fields: dict[str, Any] = {
        "id": level_id,
        "version": meta.integer("version", 1),
        "title": meta.string("title", level_id),
        "description": meta.string("description", ""),
        "length": length,
        "time_limit": meta.number("time_limit", default_limit, positive=True),
        "width": width,
        "descent_speed": descent,
        "steer_speed": ship.number("steer_speed", DEFAULTS["steer_speed"], minimum=0),
        "fov": ship.number("fov", DEFAULTS["fov"], positive=True),
        "view_above": ship.number("view_above", DEFAULTS["view_above"], minimum=0),
        "start_x": ship.number("start_x", DEFAULTS["start_x"]),
        "start_y": start_y,
        "hull_width": ship.number("hull_width", DEFAULTS["hull_width"], positive=True),
        "hull_height": ship.number("hull_height", DEFAULTS["hull_height"], positive=True),
        "suspend_after_crash": ship.number(
            "suspend_after_crash", DEFAULTS["suspend_after_crash"], minimum=0
        ),
    }
    if not 0 <= fields["start_x"] <= width:
        raise ship.fail(
            "start_x", f"must lie within the field 0..{width:g}, got {fields['start_x']:g}"
        )

    left = _wall(walls, "left", width, length)
    right = _wall(walls, "right", width, length)
    _check_walls_apart(walls, left, right, fields["start_x"], start_y)

    obstacles = tuple(
        _obstacle(source, i, t, width, length) for i, t in enumerate(top.table_list("obstacles"))
    )
    drift = tuple(_drift_zone(source, i, t, length) for i, t in enumerate(top.table_list("drift")))
    zones = sorted(drift, key=lambda z: z.y0)
    for a, b in zip(zones, zones[1:], strict=False):
        if b.y0 < a.y1:
            i = drift.index(b)
            raise BadInput(
                f"{source}: field 'drift[{i}].y0': zone starting at {b.y0:g} overlaps "
                f"the zone [{a.y0:g}, {a.y1:g})"
            )
    noise_enabled, noise, noise_sd, noise_tau = _input_noise(source, data.get("input_noise", {}))
    probes = tuple(_probe(source, i, t, length) for i, t in enumerate(top.table_list("probes")))

    level = Level(
        **fields,
        left_wall=left,
        right_wall=right,
        obstacles=tuple(sorted(obstacles, key=lambda o: (o.y, o.x))),
        drift=tuple(zones),
        input_noise_enabled=noise_enabled,
        input_noise=noise,
        input_noise_sd=noise_sd,
        input_noise_tau=noise_tau,
        probes=tuple(sorted(probes, key=lambda p: p.y)),
        aliases=tuple(aliases),
        source=source,
    )
    object.__setattr__(level, "_hash", content_hash(level.canonical()))
    return level


def _wall(walls: _Fields, side: str, width: float, length: float) -> np.ndarray:
    pts = walls.points(side)
    if np.any(np.diff(pts[:, 1]) < 0):
        i = int(np.argmax(np.diff(pts[:, 1]) < 0)) + 1
        raise walls.fail(
            f"{side}[{i}]",
            f"wall points must go down the level (y non-decreasing), got y={pts[i, 1]:g} after {pts[i - 1, 1]:g}",
        )
    if pts[0, 1] > 0 or pts[-1, 1] < length:
        raise walls.fail(
            side, f"must span the whole level y=0..{length:g}, spans {pts[0, 1]:g}..{pts[-1, 1]:g}"
        )
    bad = np.flatnonzero((pts[:, 0] < 0) | (pts[:, 0] > width))
    if bad.size:
        i = int(bad[0])
        raise walls.fail(f"{side}[{i}]", f"x={pts[i, 0]:g} lies outside the field 0..{width:g}")
    pts.setflags(write=False)
    return pts


def wall_x(wall: np.ndarray, y: np.ndarray | float) -> np.ndarray:
    """The wall's x at y (on a horizontal step, the value after the step)."""
    ys, xs = wall[:, 1], wall[:, 0]
    # np.interp needs increasing xp; for repeated y (horizontal steps) it takes
    # the last point, i.e. the wall below the step, which is what a ship meets.
    return np.interp(y, ys, xs)


def _check_walls_apart(
    walls: _Fields, left: np.ndarray, right: np.ndarray, sx: float, sy: float
) -> None:
    ys = np.union1d(left[:, 1], right[:, 1])
    # Compare at every vertex of either wall and just before it, since between
    # vertices both walls are linear and cannot cross without a sign change there.
    probe_y = np.concatenate([ys, ys - 1e-6])
    gap = _wall_x_both(right, probe_y, "max") - _wall_x_both(left, probe_y, "min")
    if np.any(gap <= 0):
        y = float(probe_y[int(np.argmin(gap))])
        raise walls.fail(
            "right",
            f"the right wall meets or crosses the left wall at y={y:.6g} (gap {float(gap.min()):g} px)",
        )
    lx, rx = float(wall_x(left, sy)), float(wall_x(right, sy))
    if not lx < sx < rx:
        raise BadInput(
            f"{walls.source}: field 'ship.start_x': start x={sx:g} lies outside the corridor {lx:g}..{rx:g} at start_y"
        )


def _wall_x_both(wall: np.ndarray, y: np.ndarray, pick: str) -> np.ndarray:
    """Wall x at y, taking the inner value on steps (min/max over both sides)."""
    fwd = np.interp(y, wall[:, 1], wall[:, 0])
    rev = np.interp(-y, -wall[::-1, 1], wall[::-1, 0])
    return np.minimum(fwd, rev) if pick == "min" else np.maximum(fwd, rev)


def _obstacle(
    source: str, i: int, table: Mapping[str, Any], width: float, length: float
) -> Obstacle:
    f = _Fields(source, table, f"obstacles[{i}].")
    x, y, r = f.number("x"), f.number("y"), f.number("r", positive=True)
    if x - r < 0 or x + r > width:
        raise f.fail("x", f"obstacle (x={x:g}, r={r:g}) lies outside the field 0..{width:g}")
    if y < 0 or y > length:
        raise f.fail("y", f"obstacle y={y:g} lies outside the level 0..{length:g}")
    return Obstacle(x, y, r)


def _drift_zone(source: str, i: int, table: Mapping[str, Any], length: float) -> DriftZone:
    f = _Fields(source, table, f"drift[{i}].")
    y0 = f.number("y0", minimum=0)
    if "height" in table and "y1" in table:
        raise f.fail("height", "give either y1 or height, not both")
    if "height" in table:
        height = f.number("height")
        if height <= 0:
            raise f.fail("height", f"must be > 0, got {height:g}")
        y1 = y0 + height
    else:
        y1 = f.number("y1")
        if y1 <= y0:
            raise f.fail("y1", f"must be greater than y0={y0:g}, got {y1:g}")
    if y1 > length:
        raise f.fail(
            "y1" if "y1" in table else "height",
            f"zone ends at {y1:g}, past the level end {length:g}",
        )
    kind = f.string("kind", "uniform")
    if kind not in ("uniform", "stochastic"):
        raise f.fail("kind", f"must be 'uniform' or 'stochastic', got {kind!r}")
    marker_raw = table.get("marker", "none")
    if not isinstance(marker_raw, str) or (marker_raw != "none" and marker_raw not in MARKERS):
        raise f.fail(
            "marker", f"unknown marker colour {marker_raw!r}; use one of none, {', '.join(MARKERS)}"
        )
    marker = None if marker_raw == "none" else marker_raw
    seg_min = f.number("segment_min", 40.0, positive=True)
    seg_max = f.number("segment_max", 200.0, positive=True)
    if seg_max < seg_min:
        raise f.fail("segment_max", f"must be >= segment_min={seg_min:g}, got {seg_max:g}")
    if kind == "uniform":
        direction = f.string("direction")
        if direction not in ("left", "right"):
            raise f.fail("direction", f"must be 'left' or 'right', got {direction!r}")
        s = f.number("strength", minimum=0)
        return DriftZone(
            y0, y1, kind, -1 if direction == "left" else 1, s, s, marker, seg_min, seg_max
        )
    strength = table.get("strength")
    if (
        not isinstance(strength, list)
        or len(strength) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in strength)
    ):
        raise f.fail(
            "strength", f"a stochastic zone needs a range [min, max] in px/s, got {strength!r}"
        )
    lo, hi = float(strength[0]), float(strength[1])
    if lo < 0 or hi < lo:
        raise f.fail("strength", f"range must satisfy 0 <= min <= max, got [{lo:g}, {hi:g}]")
    return DriftZone(y0, y1, kind, 0, lo, hi, marker, seg_min, seg_max)


def _input_noise(source: str, table: Any) -> tuple[bool, np.ndarray, float, float]:
    """Deterministic segments and/or stochastic noise; see example_annotated.toml.

    ``level`` ("none"|"weak"|"strong") or ``sd`` (not both) gives the SD of a
    per-tick multiplicative modifier with correlation time ``tau`` seconds;
    ``enabled`` defaults to true when that SD is > 0 and switches all input noise.
    """
    if not isinstance(table, dict):
        raise BadInput(f"{source}: field 'input_noise': expected a table")
    f = _Fields(source, table, "input_noise.")
    known = {"enabled", "segments", "level", "sd", "tau"}
    for key in table:
        if key not in known:
            raise f.fail(key, f"unknown key; known keys are {', '.join(sorted(known))}")
    if "level" in table and "sd" in table:
        raise f.fail("sd", "give either level (a preset) or sd, not both")
    if "level" in table:
        preset = table["level"]
        if not isinstance(preset, str) or preset not in NOISE_PRESETS:
            raise f.fail("level", f"must be one of {', '.join(NOISE_PRESETS)}, got {preset!r}")
        sd = NOISE_PRESETS[preset]
    else:
        sd = f.number("sd", 0.0, minimum=0)
    tau = f.number("tau", NOISE_TAU_DEFAULT, minimum=0)
    enabled = f.boolean("enabled", sd > 0)
    segs = table.get("segments", [])
    ok = isinstance(segs, list) and all(
        isinstance(s, list)
        and len(s) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) for c in s)
        for s in segs
    )
    if not ok:
        raise f.fail("segments", "expected a list of [y, modifier] pairs")
    arr = np.array(segs, dtype=float).reshape(-1, 2)
    if arr.size and np.any(np.diff(arr[:, 0]) < 0):
        raise f.fail("segments", "y values must be non-decreasing")
    if arr.size and np.any(arr[:, 1] < 0):
        i = int(np.argmax(arr[:, 1] < 0))
        raise f.fail(f"segments[{i}]", f"modifier must be >= 0, got {arr[i, 1]:g}")
    if enabled and not arr.size and sd == 0:
        raise f.fail("segments", "input noise is enabled but has no segments and no sd/level")
    arr.setflags(write=False)
    return enabled, arr, sd, tau


def _probe(source: str, i: int, table: Mapping[str, Any], length: float) -> Probe:
    f = _Fields(source, table, f"probes[{i}].")
    y = f.number("y", minimum=0)
    if y > length:
        raise f.fail("y", f"probe at y={y:g} lies past the level end {length:g}")
    return Probe(y, f.string("name", "soc"))


def load_level_file(path: str | Path) -> Level:
    """Read and validate a level file; every failure is a one-line BadInput."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BadInput(f"{p}: level file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{p}: cannot read level file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{p}: TOML syntax error: {exc}") from None
    return parse_level(data, str(p))
