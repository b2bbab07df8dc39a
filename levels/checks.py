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
from soclab.levels.level import LIMITS, MAX_COUNTS, DriftZone, Obstacle, Probe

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


def inner_x(wall: np.ndarray, y: np.ndarray, side: str) -> np.ndarray:
    """The wall's innermost x at each y (``y`` sorted): what a hull spanning y meets.

    On a horizontal step (several vertices at one y) every vertex at that y counts,
    so a step that reaches across the corridor and back closes it.
    """
    pick = np.maximum if side == "left" else np.minimum
    fwd = np.interp(y, wall[:, 1], wall[:, 0])
    rev = np.interp(-y, -wall[::-1, 1], wall[::-1, 0])
    out = pick(fwd, rev)
    idx = np.searchsorted(y, wall[:, 1])
    at = (idx < len(y)) & (y[np.minimum(idx, len(y) - 1)] == wall[:, 1])
    pick.at(out, idx[at], wall[at, 0])
    return out


def check_walls_apart(fail: Fail, left: np.ndarray, right: np.ndarray) -> tuple[float, float]:
    """The walls never meet; returns the y and width (px) of the corridor's narrowest gap."""
    ys = np.union1d(left[:, 1], right[:, 1])
    # Compare at every vertex of either wall and just before it, since between
    # vertices both walls are linear and cannot cross without a sign change there.
    before = ys - 1e-6
    probe_y = np.concatenate([ys, before])
    gap = np.concatenate(
        [
            inner_x(right, ys, "right") - inner_x(left, ys, "left"),
            inner_x(right, before, "right") - inner_x(left, before, "left"),
        ]
    )
    i = int(np.argmin(gap))
    if gap[i] <= 0:
        raise fail(
            "walls.right",
            f"the walls close the corridor at y={float(probe_y[i]):.6g} (gap {float(gap[i]):g} px)",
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


def _hull_hits(o: Obstacle, x: float, y: float, hull_w: float, hull_h: float) -> bool:
    """Whether circle ``o`` touches the hull rectangle centred on (x, y)."""
    dx = max(abs(o.x - x) - hull_w / 2, 0.0)
    dy = max(abs(o.y - y) - hull_h / 2, 0.0)
    return dx * dx + dy * dy < o.r * o.r


def check_start_clear(
    fail: Fail,
    obstacles: Sequence[Obstacle],
    x: float,
    y: float,
    hull_w: float,
    hull_h: float,
) -> None:
    """No obstacle may touch the hull where the ship starts (a crash before any input)."""
    for i, o in enumerate(obstacles):
        if _hull_hits(o, x, y, hull_w, hull_h):
            raise fail(
                f"obstacles[{i}]",
                f"obstacle (x={o.x:g}, y={o.y:g}, r={o.r:g}) touches the ship at its start "
                f"({x:g}, {y:g})",
            )


def check_passable(
    fail: Fail,
    obstacles: Sequence[Obstacle],
    left: np.ndarray,
    right: np.ndarray,
    hull_width: float,
) -> None:
    """At each obstacle's y, some gap between walls and obstacles must let the hull pass.

    Obstacles whose circles reach that y (alone or together) and the walls leave
    free intervals; the widest must be wider than the hull, else no run could get by.
    """
    if not obstacles:
        return
    order = sorted(range(len(obstacles)), key=lambda k: obstacles[k].y)
    ys = np.array([obstacles[k].y for k in order])
    xs = np.array([obstacles[k].x for k in order])
    rs = np.array([obstacles[k].r for k in order])
    r_max = float(rs.max())
    lx = inner_x(left, ys, "left")
    rx = inner_x(right, ys, "right")
    for n, k in enumerate(order):
        y = ys[n]
        lo, hi = np.searchsorted(ys, [y - r_max, y + r_max], side="left")
        dy = ys[lo : hi + 1] - y
        reach = rs[lo : hi + 1] ** 2 - dy**2
        near = reach > 0
        half = np.sqrt(reach[near])
        cx = xs[lo : hi + 1][near]
        blocks = sorted(zip(cx - half, cx + half, strict=True))
        edge, widest = float(lx[n]), 0.0
        for a, b in blocks:
            widest = max(widest, min(a, rx[n]) - edge)
            edge = max(edge, b)
        widest = max(widest, float(rx[n]) - edge)
        if widest <= hull_width:
            o = obstacles[k]
            raise fail(
                f"obstacles[{k}]",
                f"obstacle (x={o.x:g}, y={o.y:g}, r={o.r:g}) blocks the corridor: the widest "
                f"gap at y={o.y:g} is {max(widest, 0.0):g} px, not wider than the hull "
                f"({hull_width:g} px)",
            )


def check_drift_segments(fail: Fail, drift: Sequence[DriftZone]) -> None:
    """Stochastic zones may not need more segments than a run can draw at reset."""
    total = 0.0
    for i, z in enumerate(drift):
        if z.kind == "stochastic":
            total += (z.y1 - z.y0) / z.segment_min
            if total > MAX_COUNTS["drift_segments"]:
                raise fail(
                    f"drift[{i}].segment_min",
                    f"segment_min={z.segment_min:g} px makes up to {total:.0f} drift segments, "
                    f"more than {MAX_COUNTS['drift_segments']}",
                )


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
        if not 0 <= z.strength <= LIMITS["speed"]:
            raise fail(
                f"{where}.strength", f"must be in 0..{LIMITS['speed']:g} px/s, got {z.strength:g}"
            )
        s = z.strength
        direction = -1 if z.direction == "left" else 1
        return DriftZone(z.y0, y1, z.kind, direction, s, s, marker, z.segment_min, z.segment_max)
    if not isinstance(z.strength, tuple):
        raise fail(
            f"{where}.strength",
            f"a stochastic zone needs a range [min, max] in px/s, got {z.strength!r}",
        )
    lo, hi = z.strength
    if lo < 0 or hi < lo or hi > LIMITS["speed"]:
        raise fail(
            f"{where}.strength",
            f"range must satisfy 0 <= min <= max <= {LIMITS['speed']:g} px/s, got [{lo:g}, {hi:g}]",
        )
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
    top = LIMITS["noise_factor"]
    bad = (arr[:, 1] < 0) | (arr[:, 1] > top)
    if arr.size and np.any(bad):
        i = int(np.argmax(bad))
        raise fail(
            f"input_noise.segments[{i}]", f"modifier must be in 0..{top:g}, got {arr[i, 1]:g}"
        )
    if enabled and not arr.size and sd == 0:
        raise fail(
            "input_noise.segments", "input noise is enabled but has no segments and no sd/level"
        )
    arr.setflags(write=False)
    return arr


def check_probe(fail: Fail, i: int, p: Probe, start_y: float, length: float) -> Probe:
    """A probe is asked when the ship reaches its y: it must lie between start and end."""
    if p.y > length:
        raise fail(f"probes[{i}].y", f"probe at y={p.y:g} lies past the level end {length:g}")
    if p.y < start_y:
        raise fail(
            f"probes[{i}].y",
            f"probe at y={p.y:g} lies before the start y={start_y:g}: it would never be asked",
        )
    return p
