"""The renderer draws what a player must see: corridor, cone, obstacles, marker colours."""

from __future__ import annotations

import numpy as np
import pygame
import pytest
from soclab.levels.engine import Engine
from soclab.levels.level import MARKERS
from soclab.levels.registry import PAPER_LEVELS, load_level
from soclab.levels.render import Renderer, to_rgb_array
from soclab.levels.screenshot import screenshot


def view(level_id: str, y: float, x: float = 400.0) -> np.ndarray:
    level = load_level(level_id)
    return to_rgb_array(Renderer(level, hud=False).draw(x, y))


def has_colour(img: np.ndarray, rgb: tuple[int, int, int]) -> bool:
    return bool(np.all(img == np.array(rgb, dtype=np.uint8), axis=2).any())


def test_marked_zone_renders_its_colour_and_unmarked_none():
    assert has_colour(view("a", 2000), MARKERS["yellow"])
    assert has_colour(view("c", 2000), MARKERS["purple"])
    unmarked = view("d", 1500)  # inside the unmarked drift zone
    assert not any(has_colour(unmarked, rgb) for rgb in MARKERS.values())


def test_obstacles_and_cone_are_drawn():
    from soclab.levels import render

    img = view("b", 1300)  # the first formation is ahead
    assert has_colour(img, render.OBSTACLE)
    img = view("a", 3000)  # inside the cone: the corridor is narrower at the bottom
    corridor = np.all(img == np.array(render.CORRIDOR, dtype=np.uint8), axis=2)
    assert corridor[20].sum() > corridor[-40].sum() + 30


def test_crash_flash_and_hud():
    level = load_level("a")
    img = to_rgb_array(Renderer(level).draw(400, 500, crash_flash=True, crashes=3))
    from soclab.levels import render

    assert has_colour(img[:, :4], render.CRASH)


@pytest.mark.parametrize("level_id", PAPER_LEVELS)
def test_screenshot_png_of_each_paper_level(tmp_path, level_id):
    from soclab.experiment.bot import LookAheadBot

    path = screenshot(load_level(level_id), tmp_path / f"{level_id}.png", LookAheadBot(1).act)
    img = pygame.image.load(str(path))
    assert img.get_size() == (800, 380)


def test_rgb_array_is_deterministic():
    level = load_level("c")
    e = Engine(level, 1)
    e.reset([3])
    for _ in range(300):
        e.step([1])
    a = to_rgb_array(Renderer(level).draw(float(e.x[0]), float(e.y[0])))
    b = to_rgb_array(Renderer(level).draw(float(e.x[0]), float(e.y[0])))
    assert np.array_equal(a, b)
