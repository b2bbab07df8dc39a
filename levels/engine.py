"""The Moonlander engine: one batched step for participants and models alike.

Every agent — a person at the keyboard, the scripted bot, the model — drives
:meth:`Engine.step`. A participant is a batch of one; a simulation grid is a batch
of a thousand. The hot path has no per-ship Python loop, and each ship's state
depends only on its own seed and inputs, so a ship's trajectory is bit-identical
whether it runs alone or among 999 others (docs/design.md §3).

Units are pixels and seconds, with a fixed tick of 1/60 s (docs/design.md §1). Per tick::

    dx = (u * steer_speed * input_noise(y) * m(t) + drift(y)) * dt
    dy = descent_speed * dt

where ``input_noise(y)`` is the level's deterministic modifier segments and ``m(t)``
its stochastic modifier (:func:`~soclab.levels.disturbance.noise_modifiers`), both only
while input noise is enabled. ``m`` is drawn per ship at ``reset`` from the ship's own
seed, so a replay from level + seed + inputs meets the same noise. The drift segments
and the noise are drawn in ``levels/disturbance.py`` (callers import its names from there).

then the hull is tested against walls and obstacles. A crash is counted, the ship
is put back to the corridor middle at its current y, and collisions are suspended
for the next ``suspend_after_crash`` px; the level goes on.

Observations (:meth:`Engine.observe`) hold only what is visible within the field of
view — walls, obstacles, marker colours, the ship's own position — and never the
drift. The drift actually applied is returned in :class:`StepResult` for logging.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from soclab.common.clock import DT, TICK_HZ
from soclab.levels.disturbance import drift_tables, input_noise_table
from soclab.levels.geometry import ObstacleSet, WallProfile, rect_hits_walls
from soclab.levels.level import MARKER_CODES, Level

#: Spacing of the sampled wall / marker rows in an observation (px).
OBS_ROW_STEP = 20.0

#: Integer codes of the steering input.
LEFT, NONE, RIGHT = -1, 0, 1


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
    ``marker`` is the marker colour code (levels.format.MARKER_CODES) painted on the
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


class Engine:
    """A batch of ships on one level. Call :meth:`reset`, then :meth:`step` per tick."""

    metadata = {"tick_hz": TICK_HZ}

    def __init__(self, level: Level, n_ships: int = 1, *, input_noise: bool | None = None) -> None:
        if n_ships < 1:
            raise ValueError("n_ships must be >= 1")
        self.level = level
        self.n = n_ships
        self.dt = DT
        self.use_input_noise = level.input_noise_enabled if input_noise is None else input_noise
        self.half_w = level.hull_width / 2
        self.half_h = level.hull_height / 2
        self.left = WallProfile(level.left_wall)
        self.right = WallProfile(level.right_wall)
        for wall in (self.left, self.right):
            wall.prepare_span(self.half_h)
        xyr = np.array([[o.x, o.y, o.r] for o in level.obstacles], dtype=float).reshape(-1, 3)
        self.obstacles = ObstacleSet(xyr, self.half_h)
        self._vis = ObstacleSet(xyr, (level.view_above + level.fov) / 2)
        self.rows_dy = np.arange(-level.view_above, level.fov + 1e-9, OBS_ROW_STEP)
        self._probe_y = np.array([p.y for p in level.probes], dtype=float)
        self._noise_y = (
            np.ascontiguousarray(level.input_noise[:, 0]) if level.input_noise.size else np.zeros(0)
        )
        self._noise_m = (
            np.ascontiguousarray(level.input_noise[:, 1]) if level.input_noise.size else np.zeros(0)
        )
        self.noise_sd = level.input_noise_sd if self.use_input_noise else 0.0
        # Ticks a ship can play (the time limit ends every run before this).
        self._noise_ticks = int(np.ceil(level.time_limit / DT)) + 2
        self._noise_tn = np.ones((0, n_ships))
        # Marker of each zone, for observations: zone boundaries are shared by all ships.
        zones = level.drift
        self._zone_y0 = np.array([z.y0 for z in zones], dtype=float)
        self._zone_y1 = np.array([z.y1 for z in zones], dtype=float)
        self._zone_marker = np.array([MARKER_CODES[z.marker] for z in zones], dtype=np.int8)
        self._build_marker_table()
        # 0-d arrays of the per-tick constants: numpy converts a Python float anew in every
        # call (as costly as the operation itself for one ship); the float64 values are the same
        self._c_dt = np.array(self.dt)
        self._c_steer = np.array(level.steer_speed)
        self._c_dy = np.array(level.descent_speed * self.dt)
        self._c_length = np.array(level.length)
        self._rows = np.arange(self.n)
        self.seeds: list[np.random.SeedSequence] = []
        self.tick = 0

    # ------------------------------------------------------------------ reset
    def reset(
        self, seeds: Sequence[int | np.random.SeedSequence] | int | None = None
    ) -> Observation:
        """Start every ship at the level start; draw its disturbance from its seed.

        ``seeds`` gives one seed per ship (ints or SeedSequences). A single int is
        broadcast to every ship. Stochastic drift segments are drawn here, so the
        same seed always meets the same disturbance.
        """
        if seeds is None:
            seeds = 0
        if isinstance(seeds, int | np.integer | np.random.SeedSequence):
            seeds = [seeds] * self.n
        if len(seeds) != self.n:
            raise ValueError(f"reset needs {self.n} seeds, got {len(seeds)}")
        self.seeds = [
            s if isinstance(s, np.random.SeedSequence) else np.random.SeedSequence(int(s))
            for s in seeds
        ]
        lv = self.level
        self.tick = 0
        self.x = np.full(self.n, lv.start_x, dtype=float)
        self.y = np.full(self.n, lv.start_y, dtype=float)
        self.crashes = np.zeros(self.n, dtype=np.int64)
        self.suspended_until = np.full(self.n, -np.inf)
        self.done = np.zeros(self.n, dtype=bool)
        self._build_drift_tables()
        if self.noise_sd > 0:
            self._noise_tn = input_noise_table(lv, self.seeds, self._noise_ticks, self.noise_sd, DT)
        self._piece = np.zeros(self.n, dtype=np.int64)
        self._next_bound = self._flat_bounds[self._row_base + 1]
        self._drift = self._flat_values[self._row_base]
        self._piece_zone = self._flat_zones[self._row_base]
        self._advance_pieces()
        self._next_probe = np.searchsorted(self._probe_y, lv.start_y, side="left")
        self._next_probe = np.full(self.n, self._next_probe, dtype=np.int64)
        # y of each ship's next probe (inf when none is left), for a one-compare check.
        self._probe_y_inf = np.append(self._probe_y, np.inf)
        self._next_probe_y = self._probe_y_inf[self._next_probe]
        self._no_probe = np.full(self.n, -1, dtype=np.int64)
        self._no_probe.setflags(write=False)
        self._all_false = np.zeros(self.n, dtype=bool)
        self._all_false.setflags(write=False)
        self.zone = self._zone_of_piece()
        return self.observe()

    def _markers_at(self, rows_y: np.ndarray) -> np.ndarray:
        """Marker code painted at each y: that of the zone containing it, else 0."""
        zi = np.searchsorted(self._zone_y0, rows_y, side="right") - 1
        zc = np.maximum(zi, 0)
        inside = (zi >= 0) & (rows_y < self._zone_y1[zc])
        return np.where(inside, self._zone_marker[zc], 0).astype(np.int8)

    def _build_marker_table(self) -> None:
        """The markers as a step function of y, for one look-up per observation.

        :meth:`_markers_at` changes value only at a zone's y0 (from it on, ``side="right"``)
        or y1 (from it on, ``<``), so it is constant on [b_j, b_(j+1)) between the sorted
        breakpoints b; its value there is its value at b_j (and below b_0 that at -inf).
        ``self._mk_codes[searchsorted(b, y, "right")]`` is then :meth:`_markers_at` (y)
        exactly, for any zones (the table is built by that very function).
        """
        bounds = np.unique(np.concatenate((self._zone_y0, self._zone_y1)))
        self._mk_bounds = bounds
        self._mk_codes = (
            self._markers_at(np.concatenate(([-np.inf], bounds)))
            if bounds.size
            else np.zeros(1, dtype=np.int8)
        )

    def _build_drift_tables(self) -> None:
        """Per ship, the drift as a piecewise-constant function of y (:func:`drift_tables`).

        Row i holds ship i's piece boundaries (padded with +inf), drift value and
        zone index per piece; flattened here for the step's one-index look-up.
        """
        self._bounds, self._values, self._zone_ids = drift_tables(self.level, self.seeds)
        width = self._bounds.shape[1]
        self._width = width
        self._row_base = self._rows * width
        self._flat_bounds = self._bounds.ravel()
        self._flat_values = self._values.ravel()
        self._flat_zones = self._zone_ids.ravel()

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

    def _zone_of_piece(self) -> np.ndarray:
        return self._piece_zone

    # ------------------------------------------------------------------- step
    def step(self, action: np.ndarray | Sequence[int] | int) -> StepResult:
        """Advance every ship one tick with inputs in {-1, 0, +1} (left, none, right)."""
        lv = self.level
        u = np.asarray(action, dtype=np.int64)
        if u.ndim == 0:
            u = np.full(self.n, int(u), dtype=np.int64)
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
        if self.use_input_noise and self._noise_y.size:
            k = np.searchsorted(self._noise_y, self.y, side="right") - 1
            steer = steer * np.where(k >= 0, self._noise_m[np.maximum(k, 0)], 1.0)
        if self.noise_sd > 0:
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

    # ---------------------------------------------------------------- observe
    def observe(self) -> Observation:
        """What each ship sees now: walls, obstacles and markers in its field of view."""
        lv = self.level
        rows_y = self.y[:, None] + self.rows_dy
        x_col = self.x[:, None]
        wl = self.left.x_at(rows_y) - x_col
        wr = self.right.x_at(rows_y) - x_col
        if self._zone_y0.size:  # = self._markers_at(rows_y), by table (_build_marker_table)
            marker = self._mk_codes.take(self._mk_bounds.searchsorted(rows_y, side="right"))
        else:
            marker = np.zeros(rows_y.shape, dtype=np.int8)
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
            suspended=self.y < self.suspended_until,
        )

    def corridor_middle(self, y: np.ndarray | float) -> np.ndarray:
        """Middle of the corridor at y (where a crashed ship is put back)."""
        return 0.5 * (
            self.left.x_at(np.asarray(y, dtype=float)) + self.right.x_at(np.asarray(y, dtype=float))
        )
