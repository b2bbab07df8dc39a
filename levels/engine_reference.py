"""The engine's numpy step and observation: the reference the compiled kernels equal.

:class:`~soclab.levels.engine.Engine` holds the state and chooses per call between
these methods, which move every ship at once with numpy array operations (the hot path
has no per-ship Python loop), and the kernels of :mod:`levels.engine_kernels`, which
loop over the ships in compiled code. Both give the same numbers bit for bit
(tests/test_engine_compiled.py); the numbers of a ship depend only on its own row.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from soclab.levels.geometry import rect_hits_walls
from soclab.levels.observation import Observation, StepResult


class ReferenceStep:
    """The numpy step and observation of :class:`~soclab.levels.engine.Engine` (a mixin:
    every attribute it reads is the engine's)."""

    def _advance_pieces(self) -> bool:
        """Move each ship's piece pointer to the piece containing its y; True if any moved.

        The piece's drift (``_drift``), zone (``_piece_zone``) and the y where the next
        piece starts (``_next_bound``) are looked up only when a pointer moves.
        """
        moved = False
        while True:
            move = self.y >= self._next_bound
            if not np.count_nonzero(move):
                break
            self._piece += move
            flat = self._row_base + self._piece
            self._next_bound = self._flat_bounds[flat + 1]
            moved = True
        if moved:
            self._drift = self._flat_values[flat]
            self._piece_zone = self._flat_zones[flat]
        return moved

    def _variant_rows(self) -> Iterator[tuple[int, slice]]:
        """Per variant: its index and the slice of its ships."""
        e = self.edges
        return ((v, slice(e[v], e[v + 1])) for v in range(e.size - 1))

    def _segment_factors(self) -> np.ndarray:
        """Per ship, its variant's deterministic input-noise factor at its y: that of the
        segment holding y, 1.0 below the first segment and for a variant without them."""
        factor = np.ones(self.n)
        ne = self._noise_edges
        for v, ships in self._variant_rows():
            if ne[v] == ne[v + 1]:
                continue
            seg_y, seg_m = self._noise_y[ne[v] : ne[v + 1]], self._noise_m[ne[v] : ne[v + 1]]
            k = np.searchsorted(seg_y, self.y[ships], side="right") - 1
            factor[ships] = np.where(k >= 0, seg_m[np.maximum(k, 0)], 1.0)
        return factor

    def _markers(self, rows_y: np.ndarray) -> np.ndarray:
        """The marker code at each row of each ship: its variant's, looked up in the step
        table of :func:`~soclab.levels.variants.marker_table` (= ``markers_at(rows_y)``)."""
        marker = np.empty(rows_y.shape, dtype=np.int8)
        me = self._mk_edges
        for v, ships in self._variant_rows():
            bounds = self._mk_bounds[me[v] : me[v + 1]]
            codes = self._mk_codes[me[v] + v : me[v + 1] + v + 1]
            marker[ships] = codes.take(bounds.searchsorted(rows_y[ships], side="right"))
        return marker

    def _zone_of_piece(self) -> np.ndarray:
        return self._piece_zone

    def _step_numpy(self, u: np.ndarray) -> StepResult:
        """The reference step: every ship at once, in numpy."""
        lv = self.level
        # (ufunc reductions: the ndarray.min/max methods add a Python wrapper per call)
        if u.shape != (self.n,) or np.minimum.reduce(u) < -1 or np.maximum.reduce(u) > 1:
            raise ValueError(f"action must be {self.n} values in {{-1, 0, 1}}")
        # Ships that have finished stand still; while none has (the usual case) the
        # masks are skipped, which matters for small batches.
        all_active = not np.count_nonzero(self.done)
        drift = self._drift
        if not all_active:
            active = ~self.done
            u = np.where(active, u, 0)
            drift = np.where(active, drift, 0.0)
        steer = u * self._c_steer
        if self._noise_y.size:
            steer = steer * self._segment_factors()
        if self._stochastic:
            steer = steer * self._noise_tn[min(self.tick, self._noise_ticks - 1)]
        self.x = self.x + (steer + drift) * self._c_dt
        if all_active:
            self.y = self.y + self._c_dy
        else:
            self.y = np.where(active, self.y + lv.descent_speed * self.dt, self.y)
        self.tick += 1

        suspended = self.y < self.suspended_until
        hit = rect_hits_walls(self.left, self.right, self.x, self.y, self.half_w, self.half_h)
        if self.obstacles.n:
            hit |= self.obstacles.hits_rect(self.x, self.y, self.half_w, self.half_h)
        crashed = hit & ~suspended
        if not all_active:
            crashed &= active
        if np.count_nonzero(crashed):
            middle = 0.5 * (self.left.x_at(self.y) + self.right.x_at(self.y))
            self.x = np.where(crashed, middle, self.x)
            self.suspended_until = np.where(
                crashed, self.y + lv.suspend_after_crash, self.suspended_until
            )
            self.crashes = self.crashes + crashed
            suspended = suspended | crashed

        probe = self._no_probe
        if self._probe_y.size:
            due = self.y >= self._next_probe_y
            if not all_active:
                due &= active
            if np.count_nonzero(due):
                probe = np.where(due, self._next_probe, -1)
                self._next_probe = self._next_probe + due
                self._next_probe_y = self._probe_y_inf[self._next_probe]

        if self._advance_pieces():
            zone = self._zone_of_piece()
            zone_changed = zone != self.zone
            self.zone = zone
            if not all_active:
                zone_changed &= active
        else:  # no ship entered a new piece, so none changed zones
            zone = self.zone
            zone_changed = self._all_false
        terminated = self.y >= self._c_length
        truncated = ~terminated if self.tick * self.dt >= lv.time_limit else self._all_false
        if not all_active:
            terminated &= active
            truncated = truncated & active
        self.done = self.done | terminated
        if truncated is not self._all_false:
            self.done |= truncated
        return StepResult(
            tick=self.tick,
            t=self.tick * self.dt,
            x=self.x,
            y=self.y,
            input=u,
            drift=drift,
            crash=crashed,
            suspended=suspended,
            probe=probe,
            zone=zone,
            zone_changed=zone_changed,
            terminated=terminated,
            truncated=truncated,
        )

    def _observe_numpy(self) -> Observation:
        """The reference observation: every ship at once, in numpy."""
        lv = self.level
        rows_y = self.y[:, None] + self.rows_dy
        x_col = self.x[:, None]
        wl = self.left.x_at(rows_y) - x_col
        wr = self.right.x_at(rows_y) - x_col
        marker = self._markers(rows_y)
        vis = self._vis
        m = max(vis.max_candidates, 1)
        obs = np.zeros((self.n, m, 3))
        mask = np.zeros((self.n, m), dtype=bool)
        ids = np.empty((self.n, m), dtype=np.int64)
        ids.fill(-1)
        if vis.n:
            top = self.y - lv.view_above
            bottom = self.y + lv.fov
            i = np.searchsorted(vis.y, top - vis.r_max, side="left")
            for k in range(m):
                j = np.minimum(i + k, vis.n - 1)
                ok = (
                    ((i + k) < vis.n)
                    & (vis.y[j] + vis.r[j] >= top)
                    & (vis.y[j] - vis.r[j] <= bottom)
                )
                obs[:, k, 0] = np.where(ok, vis.x[j] - self.x, 0.0)
                obs[:, k, 1] = np.where(ok, vis.y[j] - self.y, 0.0)
                obs[:, k, 2] = np.where(ok, vis.r[j], 0.0)
                mask[:, k] = ok
                ids[:, k] = np.where(ok, vis.order[j], -1)
        return self._observation(wl, wr, obs, mask, ids, marker, self.y < self.suspended_until)

    def _observation(self, wl, wr, obs, mask, ids, marker, suspended) -> Observation:
        """The observation of this tick from its parts (both implementations build it so)."""
        return Observation(
            tick=self.tick,
            x=self.x.copy(),
            y=self.y.copy(),
            rows_dy=self.rows_dy,
            wall_left=wl,
            wall_right=wr,
            obstacles=obs,
            obstacle_mask=mask,
            obstacle_id=ids,
            marker=marker,
            suspended=suspended,
        )
