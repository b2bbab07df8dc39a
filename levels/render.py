"""Draw one tick of a level with pygame: shared by the app, replay and screenshots.

The view shows the field from ``view_above`` px above the ship to ``fov`` px ahead
of it — exactly what the model is given — so a participant never sees more than
the model. Walls are rock, marked drift zones paint their colour on the wall
edges, unmarked zones look like no zone at all. A crash flashes the screen edge;
while collisions are suspended the ship blinks.

Works headless (``SDL_VIDEODRIVER=dummy``): :meth:`Renderer.draw` returns a
Surface and :func:`to_rgb_array` turns it into an (H, W, 3) uint8 array.
"""

from __future__ import annotations

import os

import numpy as np
from soclab.levels.level import MARKERS, Level

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

SPACE = (8, 10, 24)
CORRIDOR = (24, 28, 44)
ROCK = (92, 84, 76)
ROCK_EDGE = (140, 128, 112)
OBSTACLE = (150, 140, 128)
OBSTACLE_EDGE = (200, 190, 176)
SHIP = (230, 236, 255)
SHIP_FLAME = (255, 160, 40)
CRASH = (230, 40, 40)
HUD = (220, 220, 220)
MARKER_WIDTH = 7

#: Ship outline inside its 18 x 30 hull box, as fractions of half-width/half-height.
_SHIP_SHAPE = [
    (0.0, -1.0),
    (0.55, -0.45),
    (0.6, 0.35),
    (1.0, 1.0),
    (0.35, 0.65),
    (-0.35, 0.65),
    (-1.0, 1.0),
    (-0.6, 0.35),
    (-0.55, -0.45),
]


class Renderer:
    """Draws ship-centred views of one level; ``scale`` multiplies level pixels."""

    def __init__(self, level: Level, scale: float = 1.0, hud: bool = True) -> None:
        self.level = level
        self.scale = scale
        self.hud = hud
        self.size = (round(level.width * scale), round((level.view_above + level.fov) * scale))
        self._font: pygame.font.Font | None = None

    def _font_obj(self) -> pygame.font.Font:
        if self._font is None:
            if not pygame.font.get_init():
                pygame.font.init()
            self._font = pygame.font.Font(None, max(14, round(22 * self.scale)))
        return self._font

    def to_screen(self, wx: float, wy: float, top: float) -> tuple[float, float]:
        return wx * self.scale, (wy - top) * self.scale

    @staticmethod
    def _x_on_segment(wall: np.ndarray, y: float, side: str) -> float:
        """Wall x at y; at a horizontal step, below it (side='right') or above it ('left')."""
        ys, xs = wall[:, 1], wall[:, 0]
        i = int(np.searchsorted(ys, y, side=side))
        if i <= 0:
            return float(xs[0])
        if i >= len(ys):
            return float(xs[-1])
        y0, y1 = ys[i - 1], ys[i]
        f = 0.0 if y1 == y0 else (y - y0) / (y1 - y0)
        return float(xs[i - 1] + f * (xs[i] - xs[i - 1]))

    def _wall_points(
        self, wall: np.ndarray, top: float, bottom: float
    ) -> list[tuple[float, float]]:
        """The wall polyline clipped to [top, bottom], steps kept exact at the ends."""
        ys, xs = wall[:, 1], wall[:, 0]
        inside = (ys > top) & (ys < bottom)
        pts = [(self._x_on_segment(wall, top, "right"), top)]
        pts += [(float(x), float(y)) for x, y in zip(xs[inside], ys[inside], strict=True)]
        pts.append((self._x_on_segment(wall, bottom, "left"), bottom))
        return pts

    def draw(
        self,
        x: float,
        y: float,
        *,
        surface: pygame.Surface | None = None,
        crashes: int = 0,
        crash_flash: bool = False,
        suspended: bool = False,
        tick: int = 0,
        text: str | None = None,
    ) -> pygame.Surface:
        """Draw the view around a ship at (x, y); returns the surface drawn on."""
        lv = self.level
        surf = surface if surface is not None else pygame.Surface(self.size)
        top, bottom = y - lv.view_above, y + lv.fov
        surf.fill(SPACE)
        left = self._wall_points(lv.left_wall, top, bottom)
        right = self._wall_points(lv.right_wall, top, bottom)
        # Corridor, then rock outside each wall.
        corridor = [self.to_screen(px, py, top) for px, py in left + right[::-1]]
        pygame.draw.polygon(surf, CORRIDOR, corridor)
        rock_left = (
            [self.to_screen(0, top, top)]
            + [self.to_screen(px, py, top) for px, py in left]
            + [self.to_screen(0, bottom, top)]
        )
        rock_right = (
            [self.to_screen(lv.width, top, top)]
            + [self.to_screen(px, py, top) for px, py in right]
            + [self.to_screen(lv.width, bottom, top)]
        )
        for poly, pts in ((rock_left, left), (rock_right, right)):
            pygame.draw.polygon(surf, ROCK, poly)
            pygame.draw.lines(
                surf, ROCK_EDGE, False, [self.to_screen(px, py, top) for px, py in pts], 2
            )
        for zone in lv.drift:
            if zone.marker is None or zone.y1 <= top or zone.y0 >= bottom:
                continue
            z0, z1 = max(zone.y0, top), min(zone.y1, bottom)
            colour = MARKERS[zone.marker]
            for wall in (lv.left_wall, lv.right_wall):
                pts = self._wall_points(wall, z0, z1)
                pygame.draw.lines(
                    surf,
                    colour,
                    False,
                    [self.to_screen(px, py, top) for px, py in pts],
                    max(2, round(MARKER_WIDTH * self.scale)),
                )
        for ob in lv.obstacles:
            if ob.y + ob.r < top or ob.y - ob.r > bottom:
                continue
            centre = self.to_screen(ob.x, ob.y, top)
            pygame.draw.circle(surf, OBSTACLE, centre, ob.r * self.scale)
            pygame.draw.circle(
                surf, OBSTACLE_EDGE, centre, ob.r * self.scale, max(1, round(2 * self.scale))
            )
        blink_off = suspended and (tick // 6) % 2 == 1
        if not blink_off:
            hw, hh = lv.hull_width / 2, lv.hull_height / 2
            ship = [self.to_screen(x + fx * hw, y + fy * hh, top) for fx, fy in _SHIP_SHAPE]
            flame = [
                self.to_screen(x - 0.3 * hw, y - 1.0 * hh, top),
                self.to_screen(x + 0.3 * hw, y - 1.0 * hh, top),
                self.to_screen(x, y - 1.6 * hh, top),
            ]
            pygame.draw.polygon(surf, SHIP_FLAME, flame)
            pygame.draw.polygon(surf, SHIP, ship)
        # The field of view ends here: fade the last rows so the edge reads as "not yet visible".
        fade = pygame.Surface((self.size[0], max(1, round(24 * self.scale))), pygame.SRCALPHA)
        for i in range(fade.get_height()):
            alpha = round(255 * (i + 1) / fade.get_height())
            pygame.draw.line(fade, (*SPACE, alpha), (0, i), (self.size[0], i))
        surf.blit(fade, (0, self.size[1] - fade.get_height()))
        if crash_flash:
            pygame.draw.rect(surf, CRASH, surf.get_rect(), max(4, round(10 * self.scale)))
        if self.hud:
            label = f"crashes {crashes}" + (f"   {text}" if text else "")
            surf.blit(self._font_obj().render(label, True, HUD), (8 * self.scale, 6 * self.scale))
        return surf


def to_rgb_array(surface: pygame.Surface) -> np.ndarray:
    """An (H, W, 3) uint8 copy of a surface, as Gymnasium's rgb_array expects."""
    return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)))
