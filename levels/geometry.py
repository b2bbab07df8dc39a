"""Exact, vectorised collision geometry for the ship's rectangular hull.

The hull is an axis-aligned rectangle (``hull_width`` x ``hull_height``) centred on
the ship's position. Walls are y-monotone polylines, so the region outside the
corridor at height y' is ``x < left(y')`` or ``x > right(y')``. The hull touches
the left wall exactly when its left edge lies left of the *supremum* of the wall
over the hull's y-span; for a piecewise-linear wall that supremum is attained at
the span's ends or at a vertex inside it. That makes the test exact (no sampling)
and cheap: two interpolations and a handful of vertex look-ups per ship.

``tests/test_geometry.py`` cross-checks both tests against pymunk's shape queries. The
engine's compiled step has per-ship versions of both (levels/engine_kernels.py) that give
the same results bit for bit.
"""

from __future__ import annotations

import numpy as np

try:  # the compiled kernel behind np.interp, without its Python-level argument checks
    from numpy._core._multiarray_umath import interp as _interp
except ImportError:  # pragma: no cover - older numpy
    _interp = np.interp


class WallProfile:
    """One wall polyline with vectorised x(y) and extreme-over-span queries."""

    def __init__(self, points: np.ndarray) -> None:
        self.ys = np.ascontiguousarray(points[:, 1], dtype=float)
        self.xs = np.ascontiguousarray(points[:, 0], dtype=float)
        self.n = len(self.ys)
        self._span_vertices = 1

    def prepare_span(self, half_height: float) -> None:
        """Precompute how many vertices can fall inside one hull span at most."""
        hi = np.searchsorted(self.ys, self.ys + 2 * half_height, side="right")
        self._span_vertices = int(np.max(hi - np.arange(self.n))) if self.n else 0

    def x_at(self, y: np.ndarray) -> np.ndarray:
        """x of the wall at y; on a horizontal step, the value below the step."""
        return _interp(y, self.ys, self.xs)

    def extreme_over(self, y0: np.ndarray, y1: np.ndarray, take_max: bool) -> np.ndarray:
        """max (or min) of the wall's x over each closed span [y0, y1]."""
        pick = np.maximum if take_max else np.minimum
        out = pick(self.x_at(y0), self.x_at(y1))
        # Vertices inside the closed span, including both points of a horizontal step.
        i = self.ys.searchsorted(y0, side="left")
        inside_any = self.ys.searchsorted(y1, side="right") > i
        if not inside_any.any():  # the common case: no vertex within any hull span
            return out
        for k in range(self._span_vertices):
            j = i + k
            inside = j < self.n
            jj = np.minimum(j, self.n - 1)
            inside &= self.ys[jj] <= y1
            out = np.where(inside, pick(out, self.xs[jj]), out)
        return out


class ObstacleSet:
    """Circles sorted by y, with a bounded candidate search per ship."""

    def __init__(self, xyr: np.ndarray, reach: float) -> None:
        order = np.argsort(xyr[:, 1], kind="stable") if len(xyr) else np.zeros(0, int)
        self.order = order
        self.x = np.ascontiguousarray(xyr[order, 0]) if len(xyr) else np.zeros(0)
        self.y = np.ascontiguousarray(xyr[order, 1]) if len(xyr) else np.zeros(0)
        self.r = np.ascontiguousarray(xyr[order, 2]) if len(xyr) else np.zeros(0)
        self.n = len(self.y)
        self.r_max = float(self.r.max()) if self.n else 0.0
        self.reach = reach + self.r_max
        if self.n:
            hi = np.searchsorted(self.y, self.y + 2 * self.reach, side="right")
            self.max_candidates = int(np.max(hi - np.arange(self.n)))
        else:
            self.max_candidates = 0

    def hits_rect(self, cx: np.ndarray, cy: np.ndarray, half_w: float, half_h: float) -> np.ndarray:
        """True where the rectangle centred at (cx, cy) overlaps any circle."""
        hit = np.zeros(cx.shape, dtype=bool)
        if not self.n:
            return hit
        i = np.searchsorted(self.y, cy - self.reach, side="left")
        for k in range(self.max_candidates):
            j = np.minimum(i + k, self.n - 1)
            valid = (i + k) < self.n
            dx = np.maximum(np.abs(self.x[j] - cx) - half_w, 0.0)
            dy = np.maximum(np.abs(self.y[j] - cy) - half_h, 0.0)
            r = self.r[j]
            hit |= valid & (dx * dx + dy * dy < r * r)
        return hit


def rect_hits_walls(
    left: WallProfile,
    right: WallProfile,
    cx: np.ndarray,
    cy: np.ndarray,
    half_w: float,
    half_h: float,
) -> np.ndarray:
    """True where the hull rectangle reaches past either wall."""
    y0, y1 = cy - half_h, cy + half_h
    hit_left = cx - half_w < left.extreme_over(y0, y1, take_max=True)
    hit_right = cx + half_w > right.extreme_over(y0, y1, take_max=False)
    return hit_left | hit_right
