"""Headless PNG screenshots of levels, for docs, checks and the README.

A screenshot shows the view a player has at a chosen y; by default the y whose
view holds the most of what makes the level a situation (obstacles, marked
walls, a narrowing cone). The ship is flown there by a steering policy that the
caller passes in (the command line gives it the look-ahead bot, so the ship sits
where a competent player would be): ``levels`` is the bottom layer and knows no
agent of its own (docs/design.md §3).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pygame
from soclab.levels.engine import Engine, Observation
from soclab.levels.level import Level, noise_label
from soclab.levels.render import Renderer


def interesting_y(level: Level) -> float:
    """The ship y whose view shows the most obstacles, marked walls and narrowing."""
    best_y, best = level.start_y, -1.0
    for y in np.arange(level.start_y, level.length - level.fov, 20.0):
        top, bottom = y - level.view_above, y + level.fov
        n_obs = sum(top <= o.y <= bottom for o in level.obstacles)
        marked = sum(max(0.0, min(z.y1, bottom) - max(z.y0, top)) for z in level.drift if z.marker)
        rows = np.linspace(top, bottom, 20)
        width = np.interp(rows, level.right_wall[:, 1], level.right_wall[:, 0]) - np.interp(
            rows, level.left_wall[:, 1], level.left_wall[:, 0]
        )
        narrowing = float(width.max() - width.min())
        score = 3.0 * n_obs + marked / 100.0 + narrowing / 50.0
        if score > best + 1e-9:
            best_y, best = float(y), score
    return best_y


def noise_indicator(level: Level) -> str:
    """The caption's input-noise part: "" for none, else e.g. "  input noise: weak"."""
    if not level.input_noise_enabled:
        return ""
    parts = []
    if level.input_noise_sd > 0:
        parts.append(noise_label(level.input_noise_sd))
    if level.input_noise.size:
        parts.append("segments")
    return "  input noise: " + " + ".join(parts)


#: A steering policy for one ship: the observation in, inputs in {-1, 0, +1} (shape (1,)) out.
Policy = Callable[[Observation], np.ndarray]


def screenshot(
    level: Level,
    out: str | Path,
    policy: Policy,
    at_y: float | None = None,
    seed: int = 0,
    scale: float = 1.0,
) -> Path:
    """Fly a ship steered by ``policy`` to ``at_y`` on ``level``; save the view there as a PNG.

    ``policy`` is called once per tick with the engine's observation of the one ship, as
    any agent is (the same ``step`` the app and the model drive).
    """
    target = interesting_y(level) if at_y is None else at_y
    engine = Engine(level, 1)
    obs = engine.reset(seed)
    crashed_at = -999
    while engine.y[0] < target and not engine.done[0]:
        res = engine.step(policy(obs))
        obs = engine.observe()
        if res.crash[0]:
            crashed_at = engine.tick
    surf = Renderer(level, scale=scale).draw(
        float(engine.x[0]),
        float(engine.y[0]),
        crashes=int(engine.crashes[0]),
        crash_flash=engine.tick - crashed_at < 12,
        suspended=bool(obs.suspended[0]),
        tick=engine.tick,
        text=f"{level.id}  y={engine.y[0]:.0f}{noise_indicator(level)}",
    )
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    pygame.image.save(surf, str(path))
    return path
