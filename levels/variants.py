"""The per-level tables of an engine whose ships play variants of one level.

Variants of a level differ only in what the engine applies to a ship: its drift and
its input noise (a factorial study's trials of one base level). Everything else —
walls, obstacles, probes, speeds, view, time limit — is shared, so one engine can step
the ships of all variants together (:meth:`~soclab.levels.engine.Engine.of_variants`);
a single level is one variant. What differs is held here per variant, flat, with each
variant's part found by its edges: variant ``v``'s entries of a flat table ``t`` with
edges ``e`` are ``t[e[v]:e[v + 1]]``; ship ``i`` plays variant ``variant[i]``.

* the deterministic input-noise segments (y, factor), empty for a variant whose input
  noise is off;
* the stochastic input-noise factors, one column per ship (1.0 for a ship of a variant
  without them: multiplying by 1.0 changes no float);
* the markers painted at each y, as a step function (:func:`marker_table`);
* the drift tables, one row per ship (:func:`~soclab.levels.disturbance.drift_tables`),
  padded to one width with pieces a ship never reaches.

Each ship's numbers are those of its variant's table, so a ship moves bit for bit as in
an engine of its level alone (tests/test_engine_variants.py).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from soclab.levels.disturbance import drift_tables, input_noise_table
from soclab.levels.level import MARKER_CODES, Level

#: Level fields that only the engine reads (and a level's name): levels that differ in
#: these alone are variants of one level.
ENGINE_ONLY = ("id", "drift", "input_noise")


def variant_key(level: Level) -> str:
    """Everything of ``level`` but what the engine applies: equal for its variants."""
    canon = level.canonical()
    return repr({k: v for k, v in canon.items() if k not in ENGINE_ONLY})


def check_variants(levels: Sequence[Level], sizes: Sequence[int]) -> None:
    """Raise ValueError unless ``levels`` are variants of one level, one size each."""
    if len(levels) != len(sizes) or not levels:
        raise ValueError("an engine of variants needs one size per level")
    if len({variant_key(lv) for lv in levels}) != 1:
        raise ValueError("the levels of one engine must differ only in drift and noise")


def markers_at(level: Level, rows_y: np.ndarray) -> np.ndarray:
    """Marker code painted at each y: that of the drift zone containing it, else 0."""
    zones = level.drift
    y0 = np.array([z.y0 for z in zones], dtype=float)
    y1 = np.array([z.y1 for z in zones], dtype=float)
    codes = np.array([MARKER_CODES[z.marker] for z in zones], dtype=np.int8)
    zi = np.searchsorted(y0, rows_y, side="right") - 1
    zc = np.maximum(zi, 0)
    inside = (zi >= 0) & (rows_y < y1[zc])
    return np.where(inside, codes[zc], 0).astype(np.int8)


def marker_table(level: Level) -> tuple[np.ndarray, np.ndarray]:
    """The markers as a step function of y: (bounds, codes), one look-up per row.

    :func:`markers_at` changes value only at a zone's y0 (from it on, ``side="right"``)
    or y1 (from it on, ``<``), so it is constant on [b_j, b_(j+1)) between the sorted
    breakpoints b; its value there is its value at b_j (and below b_0 that at -inf).
    ``codes[searchsorted(bounds, y, "right")]`` is then :func:`markers_at` (y) exactly,
    for any zones (the table is built by that very function); ``len(codes)`` is
    ``len(bounds) + 1`` (one 0 for a level without zones).
    """
    ys = [(z.y0, z.y1) for z in level.drift]
    bounds = np.unique(np.array(ys, dtype=float).reshape(-1))
    if not bounds.size:
        return bounds, np.zeros(1, dtype=np.int8)
    return bounds, markers_at(level, np.concatenate(([-np.inf], bounds)))


def edges(sizes: Sequence[int]) -> np.ndarray:
    """The edges of consecutive parts of the given sizes: [0, s0, s0 + s1, ...]."""
    return np.cumsum([0, *sizes]).astype(np.int64)


def noise_segments(
    levels: Sequence[Level], applied: Sequence[bool]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, factor, edges) of every variant's deterministic input-noise segments; none
    for a variant whose input noise is not ``applied``."""
    parts = [
        lv.input_noise if on else np.zeros((0, 2)) for lv, on in zip(levels, applied, strict=True)
    ]
    # own, writable, C-ordered copies: a view of the level's read-only table would be
    # another type to the compiled step, a second compile
    y = np.concatenate([np.asarray(p[:, 0], dtype=np.float64) for p in parts])
    m = np.concatenate([np.asarray(p[:, 1], dtype=np.float64) for p in parts])
    return y, m, edges([len(p) for p in parts])


def marker_tables(levels: Sequence[Level]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bounds, codes, edges) of every variant's :func:`marker_table`, each in turn:
    variant v's bounds are ``bounds[edges[v]:edges[v + 1]]``, its codes the
    ``edges[v + 1] - edges[v] + 1`` from ``codes[edges[v] + v]`` on."""
    tables = [marker_table(lv) for lv in levels]
    bounds = np.concatenate([b for b, _ in tables]).astype(np.float64)
    codes = np.concatenate([c for _, c in tables]).astype(np.int8)
    return bounds, codes, edges([len(b) for b, _ in tables])


def variant_drift_tables(
    levels: Sequence[Level], ship_edges: np.ndarray, seeds: Sequence[np.random.SeedSequence]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ship, its variant's :func:`drift_tables` row, all padded to one width (with
    +inf bounds, no drift, no zone: pieces no finite y reaches)."""
    parts = [
        drift_tables(lv, seeds[ship_edges[v] : ship_edges[v + 1]]) for v, lv in enumerate(levels)
    ]
    if len(parts) == 1:
        return parts[0]
    width = max(b.shape[1] for b, _, _ in parts)
    pads = (np.inf, 0.0, -1)

    def pad(t: np.ndarray, fill: float) -> np.ndarray:
        out = np.full((t.shape[0], width), fill, dtype=t.dtype)
        out[:, : t.shape[1]] = t
        return out

    b, v, z = ([pad(p[k], pads[k]) for p in parts] for k in range(3))
    return np.concatenate(b), np.concatenate(v), np.concatenate(z)


def variant_noise_table(
    levels: Sequence[Level],
    sds: Sequence[float],
    ship_edges: np.ndarray,
    seeds: Sequence[np.random.SeedSequence],
    n_ticks: int,
    dt: float,
) -> np.ndarray:
    """The stochastic steering factors of every ship, (n_ticks, ships): its variant's
    :func:`input_noise_table` column at the variant's SD ``sds[v]``, or 1.0 where 0."""
    cols = []
    for v, (lv, sd) in enumerate(zip(levels, sds, strict=True)):
        part = seeds[ship_edges[v] : ship_edges[v + 1]]
        cols.append(
            input_noise_table(lv, part, n_ticks, sd, dt)
            if sd > 0
            else np.ones((n_ticks, len(part)))
        )
    return np.ascontiguousarray(np.concatenate(cols, axis=1))
