"""The Moonlander engine: one batched step for participants and models alike.

Every agent — a person at the keyboard, the scripted bot, the model — drives
:meth:`Engine.step`. A participant is a batch of one; a simulation grid is a batch
of a thousand. The hot path has no per-ship Python loop: by default one compiled kernel
call per step and per observation (levels/engine_kernels.py), with the numpy version as
the reference they equal bit for bit (levels/engine_reference.py). Each ship's state
depends only on its own seed and inputs, so a ship's trajectory is bit-identical
whether it runs alone or among 999 others (docs/design.md §3). One engine can also hold
the ships of several variants of a level, which differ only in drift and input noise
(:meth:`Engine.of_variants`, levels/variants.py): each ship then meets its own variant's,
still in one kernel call per tick.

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

import numpy as np
from soclab.common.clock import DT, TICK_HZ
from soclab.common.kernels import BoundKernel, use_compiled
from soclab.levels import variants
from soclab.levels.engine_reference import ReferenceStep
from soclab.levels.geometry import ObstacleSet, WallProfile
from soclab.levels.level import Level
from soclab.levels.observation import Observation, StepResult

#: Spacing of the sampled wall / marker rows in an observation (px).
OBS_ROW_STEP = 20.0

#: Integer codes of the steering input.
LEFT, NONE, RIGHT = -1, 0, 1


class Engine(ReferenceStep):
    """A batch of ships on one level. Call :meth:`reset`, then :meth:`step` per tick.

    :meth:`of_variants` makes one for the ships of several variants of a level.
    """

    metadata = {"tick_hz": TICK_HZ}

    def __init__(
        self,
        level: Level,
        n_ships: int = 1,
        *,
        input_noise: bool | None = None,
        compiled: bool | None = None,
    ) -> None:
        applied = level.input_noise_enabled if input_noise is None else input_noise
        self._setup([level], [n_ships], [bool(applied)], compiled)

    @classmethod
    def of_variants(
        cls, levels: Sequence[Level], sizes: Sequence[int], *, compiled: bool | None = None
    ) -> Engine:
        """One engine for ``sizes[i]`` ships of each ``levels[i]``: variants of one level,
        differing only in drift and input noise (:func:`~soclab.levels.variants.variant_key`).

        Ship ``j`` of variant ``i`` is ship ``sum(sizes[:i]) + j``; it meets its own
        level's drift, input noise and markers, and moves bit for bit as in an engine of
        that level alone. One kernel call steps (observes) them all.
        """
        levels, sizes = list(levels), [int(s) for s in sizes]
        variants.check_variants(levels, sizes)
        engine = cls.__new__(cls)
        engine._setup(levels, sizes, [lv.input_noise_enabled for lv in levels], compiled)
        return engine

    def _setup(
        self,
        levels: list[Level],
        sizes: list[int],
        applied: list[bool],
        compiled: bool | None,
    ) -> None:
        """The engine of ``sizes[v]`` ships of each variant ``levels[v]``; input noise on
        where ``applied[v]``. The shared geometry and speeds are the first level's."""
        if min(sizes) < 1:
            raise ValueError("n_ships must be >= 1")
        self.level = level = levels[0]
        #: the variants, and the edges of their ships (variant v: ships edges[v]:edges[v + 1])
        self.levels = tuple(levels)
        self.edges = variants.edges(sizes)
        #: the compiled step and observation (levels/engine_kernels.py), else the numpy reference
        self.compiled = use_compiled(compiled)
        self.n = int(self.edges[-1])
        self.dt = DT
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
        # per variant (levels/variants.py): input-noise segments, SD, markers
        self._variant = np.repeat(np.arange(len(levels), dtype=np.int64), sizes)
        self._noise_y, self._noise_m, self._noise_edges = variants.noise_segments(levels, applied)
        self._noise_sds = [
            lv.input_noise_sd if on else 0.0 for lv, on in zip(levels, applied, strict=True)
        ]
        self._stochastic = max(self._noise_sds) > 0
        self._mk_bounds, self._mk_codes, self._mk_edges = variants.marker_tables(levels)
        # Ticks a ship can play (the time limit ends every run before this).
        self._noise_ticks = int(np.ceil(level.time_limit / DT)) + 2
        self._noise_tn = np.ones((0, self.n))
        # 0-d arrays of the per-tick constants: numpy converts a Python float anew in every
        # call (as costly as the operation itself for one ship); the float64 values are the same
        self._c_dt = np.array(self.dt)
        self._c_steer = np.array(level.steer_speed)
        self._c_dy = np.array(level.descent_speed * self.dt)
        self._c_length = np.array(level.length)
        self._rows = np.arange(self.n)
        self.seeds: list[np.random.SeedSequence] = []
        self.tick = 0
        # what the kernels take, packed once (level constants do not change in a run)
        self._kwalls = (self.left.ys, self.left.xs, self.right.ys, self.right.xs)
        ob = self.obstacles
        self._kobst = (ob.x, ob.y, ob.r, ob.max_candidates)
        self._kvis = (self._vis.x, self._vis.y, self._vis.r, self._vis.order, self._vis.r_max)
        self._knoise = (self._noise_y, self._noise_m, self._noise_edges)
        self._kmarkers = (self._mk_bounds, self._mk_codes, self._mk_edges)
        self._no_noise_row = np.zeros(0)
        if self.compiled:
            self._bind_kernels()

    def _bind_kernels(self) -> None:
        """The compiled step and observation and their packed constants. numba is imported
        here, at the first compiled engine, so a command that never steps one (``--help``,
        ``db``, ``levels check``) does not load it."""
        from soclab.levels import engine_kernels as kern

        level, ob = self.level, self.obstacles
        self._kern = kern
        c = np.zeros(8)
        c[kern.C_STEER], c[kern.C_DT], c[kern.C_DY] = level.steer_speed, self.dt, self._c_dy
        c[kern.C_LENGTH], c[kern.C_HALF_W], c[kern.C_HALF_H] = (
            level.length,
            self.half_w,
            self.half_h,
        )
        c[kern.C_SUSPEND], c[kern.C_REACH] = level.suspend_after_crash, ob.reach
        self._kconst = c
        self._k_step = BoundKernel(kern.step_ships)
        self._k_observe = BoundKernel(kern.observe_ships)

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
        if self._stochastic:
            self._noise_tn = variants.variant_noise_table(
                self.levels, self._noise_sds, self.edges, self.seeds, self._noise_ticks, DT
            )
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
        # (a copy: the compiled step updates the zone and the piece's zone apart, in place)
        self.zone = self._zone_of_piece().copy()
        return self.observe()

    def _build_drift_tables(self) -> None:
        """Per ship, the drift as a piecewise-constant function of y (:func:`~soclab.levels.disturbance.drift_tables`
        of its variant).

        Row i holds ship i's piece boundaries (padded with +inf), drift value and
        zone index per piece; flattened here for the step's one-index look-up.
        """
        self._bounds, self._values, self._zone_ids = variants.variant_drift_tables(
            self.levels, self.edges, self.seeds
        )
        width = self._bounds.shape[1]
        self._width = width
        self._row_base = self._rows * width
        self._flat_bounds = self._bounds.ravel()
        self._flat_values = self._values.ravel()
        self._flat_zones = self._zone_ids.ravel()
        self._ktables = (self._flat_bounds, self._flat_values, self._flat_zones, width)

    # ------------------------------------------------------------------- step
    def step(self, action: np.ndarray | Sequence[int] | int) -> StepResult:
        """Advance every ship one tick with inputs in {-1, 0, +1} (left, none, right)."""
        u = np.asarray(action, dtype=np.int64)
        if u.ndim == 0:
            u = np.full(self.n, int(u), dtype=np.int64)
        if self.compiled:
            return self._step_compiled(u)
        return self._step_numpy(u)

    def _step_compiled(self, u: np.ndarray) -> StepResult:
        """:meth:`_step_numpy` as one kernel call (levels/engine_kernels.py), the same numbers."""
        n, kern = self.n, self._kern
        if u.shape != (n,):
            raise ValueError(f"action must be {n} values in {{-1, 0, 1}}")
        u = np.ascontiguousarray(u)  # (the bound kernel takes C-ordered int64 only)
        out_f, out_i, out_b = np.empty((3, n)), np.empty((3, n), np.int64), np.empty((5, n), bool)
        noise_row = self._no_noise_row
        if self._stochastic:
            noise_row = self._noise_tn[min(self.tick, self._noise_ticks - 1)]
        time_up = (self.tick + 1) * self.dt >= self.level.time_limit
        ok = self._k_step(
            u,
            self.x,
            self.y,
            self.suspended_until,
            self.crashes,
            self.done,
            self._piece,
            self._next_bound,
            self._drift,
            self._piece_zone,
            self._next_probe,
            self._next_probe_y,
            self.zone,
            self._kwalls,
            self._kobst,
            self._variant,
            self._knoise,
            noise_row,
            self._ktables,
            self._probe_y_inf,
            self._kconst,
            time_up,
            out_f,
            out_i,
            out_b,
        )
        if not ok:
            raise ValueError(f"action must be {n} values in {{-1, 0, 1}}")
        self.tick += 1
        # the state's positions are the step's (fresh arrays, as the reference returns)
        self.x, self.y = out_f[kern.F_X], out_f[kern.F_Y]
        return StepResult(
            tick=self.tick,
            t=self.tick * self.dt,
            x=self.x,
            y=self.y,
            input=out_i[kern.I_INPUT],
            drift=out_f[kern.F_DRIFT],
            crash=out_b[kern.B_CRASH],
            suspended=out_b[kern.B_SUSPENDED],
            probe=out_i[kern.I_PROBE],
            zone=out_i[kern.I_ZONE],
            zone_changed=out_b[kern.B_ZONE_CHANGED],
            terminated=out_b[kern.B_TERMINATED],
            truncated=out_b[kern.B_TRUNCATED],
        )

    # ---------------------------------------------------------------- observe
    def observe(self) -> Observation:
        """What each ship sees now: walls, obstacles and markers in its field of view."""
        if self.compiled:
            return self._observe_compiled()
        return self._observe_numpy()

    def _observe_compiled(self) -> Observation:
        """:meth:`_observe_numpy` as one kernel call (levels/engine_kernels.py), the same numbers."""
        n, lv, rows = self.n, self.level, self.rows_dy.size
        m = max(self._vis.max_candidates, 1)
        marker = np.empty((n, rows), np.int8)
        if self._vis.n:
            obs, mask, ids = np.empty((n, m, 3)), np.empty((n, m), bool), np.empty((n, m), np.int64)
        else:
            obs, mask, ids = np.zeros((n, m, 3)), np.zeros((n, m), bool), np.full((n, m), -1)
        wl, wr, suspended = np.empty((n, rows)), np.empty((n, rows)), np.empty(n, bool)
        self._k_observe(
            self.x,
            self.y,
            self.suspended_until,
            self.rows_dy,
            self._kwalls,
            self._variant,
            self._kmarkers,
            self._kvis,
            float(lv.view_above),
            float(lv.fov),
            wl,
            wr,
            marker,
            obs,
            mask,
            ids,
            suspended,
        )
        return self._observation(wl, wr, obs, mask, ids, marker, suspended)

    def corridor_middle(self, y: np.ndarray | float) -> np.ndarray:
        """Middle of the corridor at y (where a crashed ship is put back)."""
        return 0.5 * (
            self.left.x_at(np.asarray(y, dtype=float)) + self.right.x_at(np.asarray(y, dtype=float))
        )


def warm_up(level: Level) -> None:
    """Load the compiled kernels now (on a fresh install, compile them: about 20 s of CPU
    once), by resetting and stepping a one-ship engine on ``level``.

    The app calls it before its first screen, so that the first level a participant plays
    does not open with that pause, and a recorded run's first tick follows its start.
    Nothing of the throwaway engine is kept; with the numpy reference it costs a step.
    """
    engine = Engine(level, n_ships=1)
    engine.reset([0])
    engine.step(0)
    engine.observe()
