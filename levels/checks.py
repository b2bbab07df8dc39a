"""What no single field of a level file can say: the checks across fields.

:mod:`soclab.levels.format` validates each field declaratively; these functions then
look at the document as a whole (walls that span the level and stay apart, a hull that
fits the corridor, zones that do not overlap, objects inside the field) and build the
parsed pieces. Each takes ``fail(field, problem) -> BadInput`` so every message names
the file, the field and the value in the same one-line form.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from soclab.common.errors import BadInput
from soclab.levels.level import DriftZone, Obstacle, Probe

Fail = Callable[[str, str], BadInput]


def check_wall(
    fail: Fail, side: str, points: Sequence[tuple[float, float]], width: float, length: float
) -> np.ndarray:
    """A wall as a read-only (N, 2) array going down the level and spanning it."""
    pts = np.array(points, dtype=float)
    where = f"walls.{side}"
    down = np.diff(pts[:, 1]) < 0
    if np.any(down):
        i = int(np.argmax(down)) + 1
        raise fail(
            f"{where}[{i}]",
            "wall points must go down the level (y non-decreasing), "
            f"got y={pts[i, 1]:g} after {pts[i - 1, 1]:g}",
        )
    if pts[0, 1] > 0 or pts[-1, 1] < length:
        raise fail(
            where, f"must span the whole level y=0..{length:g}, spans {pts[0, 1]:g}..{pts[-1, 1]:g}"
        )
    bad = np.flatnonzero((pts[:, 0] < 0) | (pts[:, 0] > width))
    if bad.size:
        i = int(bad[0])
        raise fail(f"{where}[{i}]", f"x={pts[i, 0]:g} lies outside the field 0..{width:g}")
    pts.setflags(write=False)
    return pts


def _wall_x_both(wall: np.ndarray, y: np.ndarray, pick: str) -> np.ndarray:
    """Wall x at y, taking the inner value on steps (min/max over both sides)."""
    fwd = np.interp(y, wall[:, 1], wall[:, 0])
    rev = np.interp(-y, -wall[::-1, 1], wall[::-1, 0])
    return np.minimum(fwd, rev) if pick == "min" else np.maximum(fwd, rev)


def check_walls_apart(fail: Fail, left: np.ndarray, right: np.ndarray) -> tuple[float, float]:
    """The walls never meet; returns the y and width (px) of the corridor's narrowest gap."""
    ys = np.union1d(left[:, 1], right[:, 1])
    # Compare at every vertex of either wall and just before it, since between
    # vertices both walls are linear and cannot cross without a sign change there.
    probe_y = np.concatenate([ys, ys - 1e-6])
    gap = _wall_x_both(right, probe_y, "max") - _wall_x_both(left, probe_y, "min")
    i = int(np.argmin(gap))
    if gap[i] <= 0:
        raise fail(
            "walls.right",
            f"the right wall meets or crosses the left wall at y={float(probe_y[i]):.6g} "
            f"(gap {float(gap[i]):g} px)",
        )
    return float(probe_y[i]), float(gap[i])


def check_fits(fail: Fail, hull_width: float, gap_y: float, gap: float) -> None:
    """A hull as wide as the corridor's narrowest gap could never pass it."""
    if hull_width >= gap:
        raise fail(
            "ship.hull_width",
            f"hull {hull_width:g} px is not narrower than the corridor, "
            f"whose gap is {gap:g} px at y={gap_y:.6g}",
        )


def check_obstacle(fail: Fail, i: int, o: Obstacle, width: float, length: float) -> Obstacle:
    where = f"obstacles[{i}]"
    if o.x - o.r < 0 or o.x + o.r > width:
        raise fail(
            f"{where}.x", f"obstacle (x={o.x:g}, r={o.r:g}) lies outside the field 0..{width:g}"
        )
    if o.y < 0 or o.y > length:
        raise fail(f"{where}.y", f"obstacle y={o.y:g} lies outside the level 0..{length:g}")
    return o


def check_drift_zone(fail: Fail, i: int, z: Any, length: float) -> DriftZone:
    """A validated ``[[drift]]`` entry (levels.format.DriftDoc) as a :class:`DriftZone`."""
    where = f"drift[{i}]"
    if z.height is not None and z.y1 is not None:
        raise fail(f"{where}.height", "give either y1 or height, not both")
    if z.height is not None:
        if z.height <= 0:
            raise fail(f"{where}.height", f"must be > 0, got {z.height:g}")
        y1, end_field = z.y0 + z.height, "height"
    elif z.y1 is None:
        raise fail(f"{where}.y1", "missing (required)")
    else:
        if z.y1 <= z.y0:
            raise fail(f"{where}.y1", f"must be greater than y0={z.y0:g}, got {z.y1:g}")
        y1, end_field = z.y1, "y1"
    if y1 > length:
        raise fail(f"{where}.{end_field}", f"zone ends at {y1:g}, past the level end {length:g}")
    if z.segment_max < z.segment_min:
        raise fail(
            f"{where}.segment_max",
            f"must be >= segment_min={z.segment_min:g}, got {z.segment_max:g}",
        )
    marker = None if z.marker == "none" else z.marker
    if z.kind == "uniform":
        if z.direction is None:
            raise fail(f"{where}.direction", "missing (required)")
        if z.direction not in ("left", "right"):
            raise fail(f"{where}.direction", f"must be 'left' or 'right', got {z.direction!r}")
        if z.strength is None:
            raise fail(f"{where}.strength", "missing (required)")
        if isinstance(z.strength, tuple):
            raise fail(
                f"{where}.strength",
                f"a uniform zone has one strength in px/s, got {list(z.strength)!r}",
            )
        if z.strength < 0:
            raise fail(f"{where}.strength", f"must be >= 0, got {z.strength:g}")
        s = z.strength
        direction = -1 if z.direction == "left" else 1
        return DriftZone(z.y0, y1, z.kind, direction, s, s, marker, z.segment_min, z.segment_max)
    if not isinstance(z.strength, tuple):
        raise fail(
            f"{where}.strength",
            f"a stochastic zone needs a range [min, max] in px/s, got {z.strength!r}",
        )
    lo, hi = z.strength
    if lo < 0 or hi < lo:
        raise fail(f"{where}.strength", f"range must satisfy 0 <= min <= max, got [{lo:g}, {hi:g}]")
    return DriftZone(z.y0, y1, z.kind, 0, lo, hi, marker, z.segment_min, z.segment_max)


def check_zones_apart(fail: Fail, drift: tuple[DriftZone, ...]) -> tuple[DriftZone, ...]:
    """The zones sorted by start; two zones may not overlap."""
    zones = sorted(drift, key=lambda z: z.y0)
    for a, b in zip(zones, zones[1:], strict=False):
        if b.y0 < a.y1:
            raise fail(
                f"drift[{drift.index(b)}].y0",
                f"zone starting at {b.y0:g} overlaps the zone [{a.y0:g}, {a.y1:g})",
            )
    return tuple(zones)


def check_input_noise(
    fail: Fail, enabled: bool, segments: Sequence[tuple[float, float]], sd: float = 0.0
) -> np.ndarray:
    """Input-noise segments as a read-only (M, 2) array of (y, modifier).

    Enabled noise needs something to apply: segments, or a stochastic SD > 0.
    """
    arr = np.array(segments, dtype=float).reshape(-1, 2)
    if arr.size and np.any(np.diff(arr[:, 0]) < 0):
        raise fail("input_noise.segments", "y values must be non-decreasing")
    if arr.size and np.any(arr[:, 1] < 0):
        i = int(np.argmax(arr[:, 1] < 0))
        raise fail(f"input_noise.segments[{i}]", f"modifier must be >= 0, got {arr[i, 1]:g}")
    if enabled and not arr.size and sd == 0:
        raise fail(
            "input_noise.segments", "input noise is enabled but has no segments and no sd/level"
        )
    arr.setflags(write=False)
    return arr


def check_probe(fail: Fail, i: int, p: Probe, length: float) -> Probe:
    if p.y > length:
        raise fail(f"probes[{i}].y", f"probe at y={p.y:g} lies past the level end {length:g}")
    return p
