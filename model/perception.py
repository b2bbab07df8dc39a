"""What the model reads off an :class:`levels.observation.Observation`, batched.

Only what is visible is used: the walls and marker colours at the sampled rows, the
obstacles in the field of view, and the ship's own position. Nothing here sees the
drift. Every method takes (N, ...) observation arrays and returns (N,) arrays; all
reductions run along a per-agent axis, so no agent's result depends on the batch.

The observation rows (``rows_dy``) are fixed for a level, so :class:`Vision`
precomputes which rows lie ahead and within the look-ahead once, as slices; the
per-tick work is then a few reductions on views.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from soclab.common.kernels import BoundKernel, use_compiled
from soclab.levels.observation import Observation

#: Lanes of the situated state (design §4.3): left / centre / right thirds of the corridor.
LANE_LEFT, LANE_CENTRE, LANE_RIGHT = 0, 1, 2
#: Formation codes: bit 4 = left lane blocked, 2 = centre, 1 = right; CONE = funnel ahead.
FORMATION_CONE = 8
FORMATION_NAMES = ("---", "--o", "-o-", "-oo", "o--", "o-o", "oo-", "ooo", "cone")
#: Obstacles whose centres lie within this many px (in y) of the nearest one form one formation.
FORMATION_DY = 60.0
#: A corridor narrowing by more than this within view (px) counts as a cone ahead.
CONE_NARROWING = 40.0
_LANE_BITS = np.array([4, 2, 1])
_LANE_CENTRES = np.array([1 / 6, 1 / 2, 5 / 6])
# 0-d arrays of constants used per tick (numpy converts a Python number in every call)
_HALF, _NARROWING = np.array(0.5), np.array(CONE_NARROWING)
_CODE_CONE, _CODE_NONE = np.array(FORMATION_CONE), np.array(0)


@cache
def _arange(n: int) -> np.ndarray:
    """0 .. n-1 (read-only, one per batch size): the row index of a per-agent gather."""
    rows = np.arange(n)
    rows.setflags(write=False)
    return rows


@cache
def _no_lead(n: int) -> np.ndarray:
    """n times -1 (read-only): the lead obstacle id when there is none."""
    ids = np.full(n, -1, dtype=np.int64)
    ids.setflags(write=False)
    return ids


def lane_of(x_rel: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Lane (0 left, 1 centre, 2 right) of relative x within the corridor [lo, hi]."""
    third = (hi - lo) * (1.0 / 3.0)
    return (x_rel >= lo + third).astype(np.int64) + (x_rel > hi - third)


class Vision:
    """Perception of one level's observations (rows fixed by the level).

    ``compiled`` (default: ``SOCLAB_KERNELS``, on) runs :meth:`clip_goal` (every tick),
    :meth:`marker_ahead` and :meth:`formation` (every CCL cycle) as one compiled call per
    batch each (model/perception_kernels.py); the numpy versions are the reference.
    """

    def __init__(
        self,
        rows_dy: np.ndarray,
        lookahead: float,
        half_w: float,
        half_h: float,
        margin: float,
        *,
        compiled: bool | None = None,
    ) -> None:
        self.compiled = use_compiled(compiled)
        if self.compiled:  # (numba is imported at the first compiled Vision, not before)
            from soclab.model import perception_kernels as pk

            self._pk = pk
            self._k_clip = BoundKernel(pk.clip_goal_agents)
            self._k_marker = BoundKernel(pk.marker_ahead_agents)
            self._k_formation = BoundKernel(pk.formation_agents)
            consts = [*_LANE_CENTRES, *_LANE_BITS, FORMATION_DY, CONE_NARROWING, FORMATION_CONE]
            self._formation_consts = np.array(consts, dtype=np.float64)
        rows_dy = np.asarray(rows_dy, dtype=np.float64)
        if np.any(np.diff(rows_dy) <= 0):
            raise ValueError("observation rows must be increasing")
        self.rows_dy = rows_dy
        self.i0 = int(np.searchsorted(rows_dy, 0.0, side="left"))  # first row at/ahead of the ship
        i1 = int(np.searchsorted(rows_dy, lookahead, side="right"))
        self.ahead = slice(self.i0, rows_dy.size)
        self.near = slice(self.i0, max(i1, self.i0 + 1))  # ship .. look-ahead
        self.ship_row = int(np.argmin(np.abs(rows_dy)))
        self.lookahead = float(lookahead)
        self.half_w, self.half_h, self.margin = float(half_w), float(half_h), float(margin)
        self._pad = np.array(self.half_w + self.margin)

    # ------------------------------------------------------------- corridor
    def corridor_near(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Narrowest corridor (left, right; relative) from the ship to the look-ahead."""
        return (
            np.maximum.reduce(obs.wall_left[:, self.near], axis=1),
            np.minimum.reduce(obs.wall_right[:, self.near], axis=1),
        )

    def clip_goal(self, obs: Observation, goal: np.ndarray) -> np.ndarray:
        """Keep an absolute goal x inside the corridor ahead (walls + half hull + margin).

        If the corridor is narrower than the hull plus margins, its middle is used.
        """
        rows = obs.wall_left.shape[1]
        if self.compiled and self.near.start < rows:
            out = np.empty(obs.x.shape)
            f64 = np.float64  # (the bound kernel checks no type: C-ordered float64 in)
            self._k_clip(
                np.ascontiguousarray(obs.x, dtype=f64),
                np.ascontiguousarray(obs.wall_left, dtype=f64),
                np.ascontiguousarray(obs.wall_right, dtype=f64),
                self.near.start,
                min(self.near.stop, rows),
                float(self._pad),
                np.ascontiguousarray(goal, dtype=f64),
                out,
            )
            return out
        lo, hi = self.corridor_near(obs)
        pad = self._pad
        lo = (obs.x + lo) + pad
        hi = (obs.x + hi) - pad
        clipped = np.minimum(np.maximum(goal, lo), hi)
        narrow = lo > hi  # (the rare case is handled apart: np.where costs as much as the rest)
        if np.count_nonzero(narrow):
            return np.where(narrow, 0.5 * (lo + hi), clipped)
        return clipped

    # ---------------------------------------------------------- situation
    def marker_ahead(self, obs: Observation) -> np.ndarray:
        """Marker code (0 none … 4 purple) of the nearest marked row at or ahead of the ship."""
        if self.compiled and obs.marker.dtype == np.int8:
            out = np.empty(obs.x.shape, dtype=np.int64)
            self._k_marker(np.ascontiguousarray(obs.marker), self.i0, out)
            return out
        mk = obs.marker[:, self.ahead]
        first = (mk > 0).argmax(axis=1)  # 0 if none is marked, and then mk[., 0] == 0
        return mk[_arange(mk.shape[0]), first].astype(np.int64)

    def position(self, obs: Observation) -> np.ndarray:
        """The ship's own lane (0 left, 1 centre, 2 right) in the corridor at its row."""
        i = self.ship_row
        return lane_of(0.0, obs.wall_left[:, i], obs.wall_right[:, i])

    def cone_ahead(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Whether the corridor narrows by more than ``CONE_NARROWING`` px within view,
        and the absolute x of the centre of its narrowest visible part (the gap)."""
        wl, wr = obs.wall_left[:, self.ahead], obs.wall_right[:, self.ahead]
        width = wr - wl
        narrow = width.argmin(axis=1)
        rows = _arange(width.shape[0])
        gap_x = obs.x + _HALF * (wl[rows, narrow] + wr[rows, narrow])
        wmax = np.maximum.reduce(width, axis=1)  # (= width.max(axis=1), without its wrapper)
        return wmax - width[rows, narrow] > _NARROWING, gap_x

    def formation(self, obs: Observation) -> dict[str, np.ndarray]:
        """The obstacle formation (or cone) the ship is heading into, per agent.

        The formation is the set of visible obstacles whose centres lie within
        ``FORMATION_DY`` of the nearest obstacle not yet passed. Its code has one bit
        per blocked lane (left 4, centre 2, right 1), lanes being thirds of the
        corridor at the obstacles' height; with no obstacle ahead, a corridor that
        narrows within view is a cone (code 8).

        Returns code, lead obstacle id (the nearest; -1 for none), the leftmost and
        rightmost obstacle x (absolute; the ship's x when there is none), and the x
        of the free lane nearest to the ship (the cone's gap in a cone).
        """
        if self.compiled and self.i0 < obs.wall_left.shape[1]:
            return self._formation_compiled(obs)
        n = obs.x.shape[0]
        rows = _arange(n)
        ob = obs.obstacles
        dx, dy, r = ob[..., 0], ob[..., 1], ob[..., 2]
        # (no obstacle in view, as on a level without any: nothing is ahead)
        seen = np.count_nonzero(obs.obstacle_mask)
        ahead = obs.obstacle_mask & (dy >= -(r + self.half_h)) if seen else obs.obstacle_mask
        cone, gap_x = self.cone_ahead(obs)
        if not seen or not np.count_nonzero(ahead):
            i = self.ship_row
            lo, hi = obs.wall_left[:, i], obs.wall_right[:, i]
            centres = lo[:, None] + (hi - lo)[:, None] * _LANE_CENTRES
            free = np.abs(centres).argmin(axis=1)
            free_x = np.where(cone, gap_x, obs.x + centres[rows, free])
            return {
                "code": np.where(cone, _CODE_CONE, _CODE_NONE),
                "lead_id": _no_lead(n),
                "xmin": obs.x,
                "xmax": obs.x,
                "free_x": free_x,
            }
        dy_a = np.where(ahead, dy, np.inf)
        nearest = np.argmin(dy_a, axis=1)
        has_obst = ahead.any(axis=1)
        y_lead = dy_a[rows, nearest]
        member = dy_a <= (y_lead + FORMATION_DY)[:, None]
        # corridor at the formation's height (nearest sampled row)
        y_ref = np.where(has_obst, y_lead, 0.0)
        ri = np.abs(self.rows_dy - y_ref[:, None]).argmin(axis=1)
        lo = obs.wall_left[rows, ri]
        hi = obs.wall_right[rows, ri]
        lanes = lane_of(dx, lo[:, None], hi[:, None])
        code = np.bitwise_or.reduce(np.where(member, _LANE_BITS[lanes], 0), axis=1)
        # (an agent with nothing ahead has every entry "member" here: its code is 0, as alone)
        code = np.where(has_obst, code, 0)
        xmin = obs.x + np.where(member, dx, np.inf).min(axis=1)
        xmax = obs.x + np.where(member, dx, -np.inf).max(axis=1)
        centres = lo[:, None] + (hi - lo)[:, None] * _LANE_CENTRES
        blocked = (code[:, None] & _LANE_BITS) > 0
        free = np.argmin(np.where(blocked, np.inf, np.abs(centres)), axis=1)
        free_x = obs.x + np.where(blocked.all(axis=1), 0.0, centres[rows, free])
        cone = cone & ~has_obst
        return {
            "code": np.where(cone, FORMATION_CONE, code),
            "lead_id": np.where(has_obst, obs.obstacle_id[rows, nearest], -1),
            "xmin": np.where(has_obst, xmin, obs.x),
            "xmax": np.where(has_obst, xmax, obs.x),
            "free_x": np.where(cone, gap_x, free_x),
        }

    def _formation_compiled(self, obs: Observation) -> dict[str, np.ndarray]:
        """:meth:`formation` in one kernel call (model/perception_kernels.py), the same numbers."""
        n, pk = obs.x.shape[0], self._pk
        out_f, out_i = np.empty((3, n)), np.empty((2, n), dtype=np.int64)
        f64 = np.float64  # (the bound kernel checks no type: C-ordered arrays of its dtypes)
        self._k_formation(
            np.ascontiguousarray(obs.x, dtype=f64),
            np.ascontiguousarray(obs.wall_left, dtype=f64),
            np.ascontiguousarray(obs.wall_right, dtype=f64),
            np.ascontiguousarray(obs.obstacles, dtype=f64),
            np.ascontiguousarray(obs.obstacle_mask, dtype=np.bool_),
            np.ascontiguousarray(obs.obstacle_id, dtype=np.int64),
            self.rows_dy,
            self.i0,
            self.ship_row,
            self.half_h,
            self._formation_consts,
            out_f,
            out_i,
        )
        return {
            "code": out_i[pk.I_CODE],
            "lead_id": out_i[pk.I_LEAD],
            "xmin": out_f[pk.F_XMIN],
            "xmax": out_f[pk.F_XMAX],
            "free_x": out_f[pk.F_FREE_X],
        }
