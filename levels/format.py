"""The level file format: read and validate a Moonlander level file into a :class:`Level`.

A level is a human-editable TOML file (``levels/example_annotated.toml`` shows every
field with a comment; docs/design.md §1-2). The document's shape is declared by the
pydantic models below (unknown keys are errors that name the nearest known key; NaN
and inf are rejected wherever a number goes, wall points included). What no single
field can say (walls apart, zones not overlapping, a hull that fits the corridor, a
level that ends) is checked afterwards on the validated document. Anything wrong
raises :class:`~soclab.common.errors.BadInput`, one line naming the file, the field
and the offending value, because an experimenter editing a level needs to know exactly
what to fix.

The parsed types, the marker colours and the content hash live in
:mod:`soclab.levels.level` and are imported from there.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, field_validator
from pydantic_core import PydanticCustomError
from soclab.common.errors import BadInput
from soclab.common.safeload import bounded, load_toml
from soclab.common.validation import Flag, InputModel, Number, Text, Whole, _number, validate
from soclab.levels.checks import (
    check_drift_segments,
    check_drift_zone,
    check_fits,
    check_input_noise,
    check_obstacle,
    check_passable,
    check_probe,
    check_start_clear,
    check_wall,
    check_walls_apart,
    check_zones_apart,
)
from soclab.levels.level import (
    DEFAULTS,
    LIMITS,
    MARKERS,
    MAX_COUNTS,
    MAX_DURATION_S,
    MAX_TIME_LIMIT_S,
    MIN_TIME_LIMIT_S,
    NOISE_PRESETS,
    NOISE_TAU_DEFAULT,
    Level,
    Obstacle,
    Probe,
    content_hash,
    wall_x,
)

__all__ = [
    "LevelDocument",
    "load_level_file",
    "parse_level",
]

_ID_RE = re.compile(r"^[a-z0-9][a-z0-9_\-]{0,63}$")


def _points(value: Any) -> Any:
    """Wall points keep their old message for a wrong shape; numbers are checked per entry."""
    ok = isinstance(value, list) and len(value) >= 2
    ok = ok and all(isinstance(p, list) and len(p) == 2 for p in value)
    if not ok:
        raise PydanticCustomError(
            "points",
            "expected a list of at least two [x, y] points, got {v}",
            {"v": repr(value)[:80]},
        )
    return value


def _strength(value: Any) -> Any:
    """A strength is a number (uniform) or a [min, max] range (stochastic)."""
    if isinstance(value, list):
        if len(value) != 2:
            raise PydanticCustomError(
                "range", "expected a number or a range [min, max], got {v}", {"v": repr(value)}
            )
        return (_number(value[0]), _number(value[1]))
    return _number(value)


Points = Annotated[
    list[tuple[Number, Number]],
    BeforeValidator(_points),
    Field(max_length=MAX_COUNTS["wall_points"]),
]
Strength = Annotated[float | tuple[float, float], BeforeValidator(_strength)]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
Speed = Annotated[Number, Field(le=LIMITS["speed"])]
View = Annotated[Number, Field(le=LIMITS["fov"])]
Hull = Annotated[Number, Field(gt=0, le=LIMITS["hull"])]


class MetaDoc(InputModel):
    """``[level]``: identity and extent."""

    id: Text
    version: Whole = 1
    title: Text | None = None
    description: Text = ""
    aliases: list[Text] = []
    width: Annotated[Number, Field(gt=0, le=LIMITS["width"])] = DEFAULTS["width"]
    length: Annotated[Number, Field(gt=0, le=LIMITS["length"])]
    time_limit: Annotated[Number, Field(ge=MIN_TIME_LIMIT_S, le=MAX_TIME_LIMIT_S)] | None = None

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        if not _ID_RE.fullmatch(v):
            raise ValueError(f"must be lower-case letters, digits, '_' or '-', got {v!r}")
        return v


class ShipDoc(InputModel):
    """``[ship]``: speeds, view and hull (px, px/s)."""

    descent_speed: Annotated[Speed, Field(gt=0)] = DEFAULTS["descent_speed"]
    steer_speed: Annotated[Speed, Field(ge=0)] = DEFAULTS["steer_speed"]
    fov: Annotated[View, Field(gt=0)] = DEFAULTS["fov"]
    view_above: Annotated[View, Field(ge=0)] = DEFAULTS["view_above"]
    start_x: Number = DEFAULTS["start_x"]
    start_y: NonNegative = DEFAULTS["start_y"]
    hull_width: Hull = DEFAULTS["hull_width"]
    hull_height: Hull = DEFAULTS["hull_height"]
    suspend_after_crash: Annotated[Number, Field(ge=0, le=LIMITS["length"])] = DEFAULTS[
        "suspend_after_crash"
    ]


class WallsDoc(InputModel):
    """``[walls]``: the corridor's borders as polylines down the level."""

    left: Points
    right: Points


class ObstacleDoc(InputModel):
    """``[[obstacles]]``: a circle."""

    x: Number
    y: Number
    r: Annotated[Number, Field(gt=0, le=LIMITS["width"])]


class DriftDoc(InputModel):
    """``[[drift]]``: a band of drift; ``y1`` or ``height`` ends it."""

    y0: NonNegative
    y1: Number | None = None
    height: Number | None = None
    kind: Literal["uniform", "stochastic"] = "uniform"
    direction: Text | None = None
    strength: Strength | None = None
    marker: Text = "none"
    segment_min: Annotated[Number, Field(ge=LIMITS["segment_min"])] = 40.0
    segment_max: Annotated[Number, Field(ge=LIMITS["segment_min"])] = 200.0

    @field_validator("marker")
    @classmethod
    def _marker(cls, v: str) -> str:
        if v != "none" and v not in MARKERS:
            raise ValueError(f"unknown marker colour {v!r}; use one of none, {', '.join(MARKERS)}")
        return v


class InputNoiseDoc(InputModel):
    """``[input_noise]``: a multiplicative steering factor.

    Deterministic ``segments`` (piecewise constant in y) and/or stochastic noise:
    ``level`` ("none"|"weak"|"strong") or ``sd`` (not both) gives the SD of a per-tick
    modifier with correlation time ``tau`` seconds, drawn from the run's seed;
    ``enabled`` defaults to true when that SD is > 0 and switches all input noise.
    """

    enabled: Flag | None = None
    segments: Annotated[
        list[tuple[Number, Number]], Field(max_length=MAX_COUNTS["noise_segments"])
    ] = []
    level: Literal["none", "weak", "strong"] | None = None
    sd: Annotated[Number, Field(ge=0, le=LIMITS["noise_sd"])] | None = None
    tau: Annotated[Number, Field(ge=0, le=LIMITS["noise_tau"])] = NOISE_TAU_DEFAULT

    @property
    def noise_sd(self) -> float:
        if self.level is not None:
            return NOISE_PRESETS[self.level]
        return 0.0 if self.sd is None else self.sd

    @property
    def is_enabled(self) -> bool:
        return self.noise_sd > 0 if self.enabled is None else self.enabled


class ProbeDoc(InputModel):
    """``[[probes]]``: a sense-of-control question at a y."""

    y: NonNegative
    name: Text = "soc"


class LevelDocument(InputModel):
    """A whole level file."""

    level: MetaDoc
    ship: ShipDoc = ShipDoc()
    walls: WallsDoc
    obstacles: Annotated[list[ObstacleDoc], Field(max_length=MAX_COUNTS["obstacles"])] = []
    drift: Annotated[list[DriftDoc], Field(max_length=MAX_COUNTS["drift"])] = []
    input_noise: InputNoiseDoc = InputNoiseDoc()
    probes: Annotated[list[ProbeDoc], Field(max_length=MAX_COUNTS["probes"])] = []


def parse_level(data: Mapping[str, Any], source: str = "<level>") -> Level:
    """Validate parsed TOML data and build a :class:`Level`.

    Raises BadInput naming ``source``, the field and the value for the first problem.
    """
    doc = bounded(source, lambda: validate(LevelDocument, data, source))
    meta, ship = doc.level, doc.ship
    length, width = meta.length, meta.width

    def fail(where: str, problem: str) -> BadInput:
        return BadInput(f"{source}: field '{where}': {problem}")

    if ship.start_y >= length:
        raise fail(
            "ship.start_y", f"must lie before the level end {length:g}, got {ship.start_y:g}"
        )
    duration = (length - ship.start_y) / ship.descent_speed
    if duration > MAX_DURATION_S:
        raise fail(
            "ship.descent_speed",
            f"the level would take {duration:.0f} s from start to end at {ship.descent_speed:g} "
            f"px/s, more than {MAX_DURATION_S:.0f} s (wrong units?)",
        )
    if not 0 <= ship.start_x <= width:
        raise fail("ship.start_x", f"must lie within the field 0..{width:g}, got {ship.start_x:g}")

    left = check_wall(fail, "left", doc.walls.left, width, length)
    right = check_wall(fail, "right", doc.walls.right, width, length)
    gap_y, gap = check_walls_apart(fail, left, right)
    check_fits(fail, ship.hull_width, gap_y, gap)
    lx, rx = float(wall_x(left, ship.start_y)), float(wall_x(right, ship.start_y))
    if not lx < ship.start_x < rx:
        raise fail(
            "ship.start_x",
            f"start x={ship.start_x:g} lies outside the corridor {lx:g}..{rx:g} at start_y",
        )

    obstacles = tuple(
        check_obstacle(fail, i, Obstacle(o.x, o.y, o.r), width, length)
        for i, o in enumerate(doc.obstacles)
    )
    check_start_clear(
        fail, obstacles, ship.start_x, ship.start_y, ship.hull_width, ship.hull_height
    )
    check_passable(fail, obstacles, left, right, ship.hull_width)
    drift = tuple(check_drift_zone(fail, i, z, length) for i, z in enumerate(doc.drift))
    zones = check_zones_apart(fail, drift)
    check_drift_segments(fail, drift)
    nd = doc.input_noise
    if nd.level is not None and nd.sd is not None:
        raise fail("input_noise.sd", "give either level (a preset) or sd, not both")
    noise = check_input_noise(fail, nd.is_enabled, nd.segments, nd.noise_sd)
    probes = tuple(
        check_probe(fail, i, Probe(p.y, p.name), ship.start_y, length)
        for i, p in enumerate(doc.probes)
    )

    level = Level(
        id=meta.id,
        version=meta.version,
        title=meta.id if meta.title is None else meta.title,
        description=meta.description,
        length=length,
        time_limit=1.5 * duration + 5.0 if meta.time_limit is None else meta.time_limit,
        width=width,
        descent_speed=ship.descent_speed,
        steer_speed=ship.steer_speed,
        fov=ship.fov,
        view_above=ship.view_above,
        start_x=ship.start_x,
        start_y=ship.start_y,
        hull_width=ship.hull_width,
        hull_height=ship.hull_height,
        suspend_after_crash=ship.suspend_after_crash,
        left_wall=left,
        right_wall=right,
        obstacles=tuple(sorted(obstacles, key=lambda o: (o.y, o.x))),
        drift=zones,
        input_noise_enabled=nd.is_enabled,
        input_noise=noise,
        input_noise_sd=nd.noise_sd,
        input_noise_tau=nd.tau,
        probes=tuple(sorted(probes, key=lambda p: p.y)),
        aliases=tuple(meta.aliases),
        source=source,
    )
    object.__setattr__(level, "_hash", content_hash(level.canonical()))
    return level


def load_level_file(path: str | Path) -> Level:
    """Read and validate a level file; every failure is a one-line BadInput."""
    p = Path(path)
    data = load_toml(p, "level file")
    return bounded(str(p), lambda: parse_level(data, str(p)))
