"""The app's window: opening it, pacing frames to the display, and drawing text.

Everything here is about pixels and time on the screen, nothing about the task:
the window is opened with SDL's signal handlers off (a SIGTERM stays a signal, see
``common/signals.py``), the refresh rate is measured, and :meth:`Display.flip`
shows a frame and returns its interval, pacing itself to a fixed schedule of
deadlines when the display does not block on vsync.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pygame
from soclab.common import signals

BG = (8, 10, 24)
TEXT = (230, 230, 230)
ACCENT = (255, 200, 60)
SIZE = (800, 600)


@dataclass
class AppConfig:
    """What a session looks like; stored (hashed) with the session."""

    pilot: bool = True
    scale: str = "1-7"
    probe_every: float | None = None
    break_seconds: float = 10.0
    fullscreen: bool = False
    window_scale: float = 1.5
    screenshot_dir: Path | None = None
    auto_screenshots: bool = False
    #: False (``--fast``, simulated participants only): ticks and frames as fast as the
    #: machine allows; a tick's data do not depend on wall time, so they are the same.
    paced: bool = True


class Display:
    """The window, its refresh, frame pacing, fonts, text screens and screenshots."""

    def __init__(self, config: AppConfig) -> None:
        self.cfg = config
        self.screen: pygame.Surface | None = None
        self.refresh_hz = 60.0
        self.vsync = False
        self._last_flip = time.perf_counter()
        self._deadline = self._last_flip
        self._font_cache: dict[int, pygame.font.Font] = {}
        self._shots = 0

    def open(self, title: str) -> dict[str, Any]:
        """Open the window and measure the display's refresh; returns display info."""
        # The window's X11 class is "soclab", so lab scripts (and our Xvfb test) find it
        # with `xdotool search --class soclab`.
        os.environ["SDL_VIDEO_X11_WMCLASS"] = "soclab"  # pygame sets argv[0] on import
        # SDL would turn SIGINT/SIGTERM into a window close (and the "Quit?" dialog);
        # a signal must stop the session, a close button must ask the person.
        os.environ["SDL_NO_SIGNAL_HANDLERS"] = "1"
        pygame.display.init()
        pygame.font.init()
        signals.reassert()
        # SCALED lets SDL fit the 800x600 logical screen to any display; the dummy
        # driver (tests, benchmarks) has no renderer to scale with.
        flags = 0 if pygame.display.get_driver() == "dummy" else pygame.SCALED
        if self.cfg.fullscreen:
            flags |= pygame.FULLSCREEN
        try:
            self.screen = pygame.display.set_mode(SIZE, flags, vsync=1)
        except pygame.error:
            self.screen = pygame.display.set_mode(SIZE, flags)
        pygame.display.set_caption(title)
        pygame.key.set_repeat()  # no auto-repeat: one KEYDOWN per press
        signals.reassert()
        self.refresh_hz, self.vsync = self._measure_refresh()
        info = pygame.display.Info()
        return {
            "width": int(info.current_w),
            "height": int(info.current_h),
            "refresh_hz": self.refresh_hz,
            "vsync": self.vsync,
            "driver": pygame.display.get_driver(),
            "fullscreen": self.cfg.fullscreen,
        }

    def _measure_refresh(self) -> tuple[float, bool]:
        """Median flip interval over 30 flips; without vsync, the nominal 60 Hz."""
        stamps = []
        for _ in range(31):
            self.screen.fill(BG)
            pygame.display.flip()
            stamps.append(time.perf_counter())
        median = float(np.median(np.diff(stamps)))
        if median > 0.004:  # flips block: the display paces us
            return 1.0 / median, True
        return 60.0, False

    def restart_pacing(self) -> None:
        """Start the frame schedule afresh (after a screen that stopped the game clock)."""
        self._last_flip = self._deadline = time.perf_counter()

    def frame_due(self) -> bool:
        """Whether a refresh period has passed since the last frame was shown."""
        return time.perf_counter() - self._last_flip >= 1.0 / self.refresh_hz

    def flip(self) -> float:
        """Show the frame; pace to the refresh when the display does not. Returns the interval in ms.

        Without vsync, frames follow a fixed schedule of deadlines one period apart
        (not "one period after the last flip"), so the time spent drawing and
        flipping does not stretch every interval.
        """
        period = 1.0 / self.refresh_hz
        if not self.vsync and self.cfg.paced:
            now = time.perf_counter()
            self._deadline = max(self._deadline + period, now - period)
            while (remaining := self._deadline - time.perf_counter()) > 0:
                if remaining > 0.002:
                    time.sleep(remaining - 0.0015)
        pygame.display.flip()
        now = time.perf_counter()
        interval = (now - self._last_flip) * 1000.0
        self._last_flip = now
        return interval

    def font(self, size: int) -> pygame.font.Font:
        if size not in self._font_cache:
            self._font_cache[size] = pygame.font.Font(None, size)
        return self._font_cache[size]

    def save_screenshot(self, name: str) -> Path | None:
        """The screen as a numbered PNG in ``--screenshot-dir`` (None without one)."""
        if self.cfg.screenshot_dir is None:
            return None
        self.cfg.screenshot_dir.mkdir(parents=True, exist_ok=True)
        self._shots += 1
        path = self.cfg.screenshot_dir / f"{self._shots:03d}_{name}.png"
        pygame.image.save(self.screen, str(path))
        return path

    def draw_text(
        self, paragraphs: list[str], *, title: str | None = None, footer: str | None = None
    ) -> None:
        """A text screen: paragraphs wrapped to the screen, in the largest size that fits."""
        self.screen.fill(BG)
        top = 60
        if title:
            img = self.font(44).render(title, True, ACCENT)
            self.screen.blit(img, (400 - img.get_width() // 2, top))
            top += 70
        for size in (28, 26, 24, 22, 20, 18):
            font = self.font(size)
            lines = self._wrap(paragraphs, font, 680)
            step = round(size * 1.1)
            if top + len(lines) * step <= 540:
                break
        y = top
        for line in lines:
            if line:
                self.screen.blit(font.render(line, True, TEXT), (60, y))
            y += step
        if footer:
            img = self.font(26).render(footer, True, ACCENT)
            self.screen.blit(img, (400 - img.get_width() // 2, 560))
        self.pilot_marker()

    @staticmethod
    def _wrap(paragraphs: list[str], font: pygame.font.Font, width: int) -> list[str]:
        """Words flowed into lines no wider than ``width`` px; a blank line between paragraphs."""
        lines: list[str] = []
        for para in paragraphs:
            line = ""
            for word in para.split():
                trial = f"{line} {word}".strip()
                if font.size(trial)[0] <= width or not line:
                    line = trial
                else:
                    lines.append(line)
                    line = word
            lines += [line, ""]
        return lines[:-1]

    def pilot_marker(self) -> None:
        """The red PILOT label of pilot sessions, on every screen."""
        if self.cfg.pilot:
            img = self.font(24).render("PILOT", True, (255, 80, 80))
            self.screen.blit(img, (800 - img.get_width() - 10, 8))
