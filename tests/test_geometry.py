"""The engine's exact hull tests agree with pymunk's collision detection."""

from __future__ import annotations

import numpy as np
import pymunk
import pytest
from soclab.levels.engine import Engine
from soclab.levels.geometry import ObstacleSet, WallProfile, rect_hits_walls
from soclab.levels.registry import load_level


def pymunk_world(level) -> pymunk.Space:
    space = pymunk.Space()
    for wall in (level.left_wall, level.right_wall):
        for a, b in zip(wall[:-1], wall[1:], strict=True):
            space.add(pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0))
    for ob in level.obstacles:
        space.add(pymunk.Circle(space.static_body, ob.r, (ob.x, ob.y)))
    return space


@pytest.mark.parametrize("level_id", ["a", "b", "e"])
def test_hull_collisions_match_pymunk(level_id):
    level = load_level(level_id)
    space = pymunk_world(level)
    body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    hull = pymunk.Poly.create_box(body, (level.hull_width, level.hull_height))
    space.add(body, hull)
    rng = np.random.Generator(np.random.PCG64(11))
    n = 4000
    # Sample near walls, cone vertices, steps and obstacles, where mistakes would show.
    ys = rng.uniform(0, level.length, n)
    xs = rng.uniform(230, 570, n)
    feats = (
        [(o.x, o.y) for o in level.obstacles]
        + [tuple(p) for p in level.left_wall]
        + [tuple(p) for p in level.right_wall]
    )
    k = rng.integers(0, len(feats), n // 2)
    xs[: n // 2] = np.array([feats[i][0] for i in k]) + rng.uniform(-45, 45, n // 2)
    ys[: n // 2] = np.array([feats[i][1] for i in k]) + rng.uniform(-45, 45, n // 2)
    ys = np.clip(ys, 0, level.length)
    e = Engine(level, 1)
    # pymunk's walls are lines, ours are solid rock beyond them; they agree while the
    # ship's centre is inside the corridor, which is the only place a ship can be.
    inside = (xs > e.left.x_at(ys)) & (xs < e.right.x_at(ys))
    xs, ys = xs[inside], ys[inside]
    n = len(xs)

    mine = rect_hits_walls(e.left, e.right, xs, ys, e.half_w, e.half_h) | e.obstacles.hits_rect(
        xs, ys, e.half_w, e.half_h
    )
    theirs = np.zeros(n, dtype=bool)
    for i in range(n):
        body.position = (float(xs[i]), float(ys[i]))
        space.reindex_shapes_for_body(body)
        theirs[i] = bool(space.shape_query(hull))
    assert mine.sum() > n // 10 and (~mine).sum() > n // 10  # both outcomes well represented
    assert np.array_equal(mine, theirs), np.flatnonzero(mine != theirs)[:10]


def test_wall_extreme_includes_horizontal_steps():
    wall = WallProfile(np.array([[250.0, 0], [350, 1000], [250, 1000], [250, 2000]]))
    wall.prepare_span(15)
    # A span just below the step still reaches the cone's tip at x=350.
    assert wall.extreme_over(np.array([990.0]), np.array([1020.0]), take_max=True)[0] == 350
    assert wall.extreme_over(np.array([1000.5]), np.array([1030.0]), take_max=True)[0] == 250


def test_obstacles_far_away_are_not_hit():
    obs = ObstacleSet(np.array([[400.0, 500, 25]]), 15)
    assert not obs.hits_rect(np.array([400.0]), np.array([300.0]), 9, 15)[0]
    assert obs.hits_rect(np.array([400.0]), np.array([470.0]), 9, 15)[0]
