"""The app's screens between the game's ticks: text pages, quit, pause, probes, countdown.

Each screen runs its own small loop of read events → draw → flip until the person
(or a simulated participant, by posted key events) answers. The game clock stands
still meanwhile; the level loop (:mod:`soclab.experiment.app`) restarts its pacing
afterwards. Event reading lives here too, because every screen and the level loop
read the keyboard, the window's close button and focus changes the same way: one
key state built from KEYDOWN/KEYUP events stamped with ``time.perf_counter_ns()``
the moment they are read, and every event logged to the current run.
"""

from __future__ import annotations

import math
import time
from typing import Any

import pygame
from soclab.experiment.agents import LEFT_KEYS, RIGHT_KEYS
from soclab.experiment.display import ACCENT, BG, TEXT, AppConfig, Display
from soclab.experiment.texts import ParticipantTexts


class QuitSession(Exception):
    """The participant (or experimenter) confirmed quitting; data stay recorded."""


def _inject(key: int) -> None:
    pygame.event.post(
        pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0, injected=True)
    )


class Screens(Display):
    """Input, logging and the interactive screens of a session (no game logic)."""

    def __init__(self, config: AppConfig, agent, recorder, texts: ParticipantTexts) -> None:
        super().__init__(config)
        self.agent = agent
        self.rec = recorder
        self.texts = texts
        self.held: set[int] = set()
        self.run_id: int | None = None
        self.tick = 0
        #: Probes answered and pauses taken in the current run (for its summary).
        self.run_probes = 0
        self.run_pauses = 0

    # ------------------------------------------------------------ events
    def log(self, kind: str, payload: dict | None = None, t_ns: int | None = None) -> None:
        """An event of the current run (none before the first level starts)."""
        if self.run_id is not None:
            self.rec.record_event(self.run_id, self.tick, kind, payload=payload, t_ns=t_ns)

    def handle_events(self, in_level: bool) -> list[pygame.event.Event]:
        """Read all pending events: key state, logging, pause on Escape or focus loss.

        Returns the KEYDOWN events a screen may answer to. The window's close button
        asks "Quit?" (a signal never gets here: it raises ``Terminated`` instead).
        """
        keys = []
        for ev in pygame.event.get():
            t_ns = time.perf_counter_ns()
            if ev.type == pygame.QUIT:
                self.log("quit_request", {"source": "window"}, t_ns)
                if self.confirm_quit():
                    raise QuitSession("window closed")
            elif ev.type in (pygame.KEYDOWN, pygame.KEYUP):
                down = ev.type == pygame.KEYDOWN
                if ev.key in LEFT_KEYS + RIGHT_KEYS:
                    (self.held.add if down else self.held.discard)(ev.key)
                    self.log(
                        "key_down" if down else "key_up",
                        {
                            "key": pygame.key.name(ev.key),
                            "injected": bool(getattr(ev, "injected", False)),
                        },
                        t_ns,
                    )
                if down and ev.key == pygame.K_F12:
                    path = self.save_screenshot("f12")
                    self.log("screenshot", {"path": str(path) if path else None}, t_ns)
                elif down and ev.key == pygame.K_ESCAPE and in_level:
                    self.pause("escape")
                elif down:
                    keys.append(ev)
            elif ev.type == getattr(pygame, "WINDOWFOCUSLOST", -1):
                self.log("focus_lost", None, t_ns)
                if in_level and not self.agent.automatic:
                    self.pause("focus_lost")
            elif ev.type == getattr(pygame, "WINDOWFOCUSGAINED", -1):
                self.log("focus_gained", None, t_ns)
        return keys

    def steering_input(self) -> int:
        """The input of this tick from the held keys: both or none held means none."""
        left = any(k in self.held for k in LEFT_KEYS)
        right = any(k in self.held for k in RIGHT_KEYS)
        return int(right) - int(left)

    # ------------------------------------------------------------ screens
    def wait_keys(
        self,
        lines: list[str],
        accept: dict[int, str],
        *,
        title: str | None = None,
        footer: str | None = None,
        min_seconds: float = 0.0,
        auto: str | None = None,
        shot: str | None = None,
    ) -> str:
        """Show a text screen until one of ``accept`` is pressed (after ``min_seconds``)."""
        start = time.perf_counter()
        frames = 0
        while True:
            ready = time.perf_counter() - start >= min_seconds
            if self.agent.automatic and ready and auto is not None and frames >= 3:
                _inject(next(k for k, v in accept.items() if v == auto))
            for ev in self.handle_events(in_level=False):
                if ready and ev.key in accept:
                    return accept[ev.key]
            self.draw_text(lines, title=title, footer=footer if ready else None)
            self.flip()
            if frames == 2 and shot and self.cfg.auto_screenshots:
                self.save_screenshot(shot)
            frames += 1

    def confirm_quit(self) -> bool:
        """ "Quit?": Y stops the session (everything recorded is kept), N or Escape goes back."""
        answer = self.wait_keys(
            ["Do you really want to stop the session?", "Everything recorded so far is kept."],
            {pygame.K_y: "yes", pygame.K_n: "no", pygame.K_ESCAPE: "no"},
            title="Quit?",
            footer="Y = stop the session    N = go back",
        )
        self.log("quit_confirmed" if answer == "yes" else "quit_cancelled")
        return answer == "yes"

    def pause(self, reason: str) -> None:
        """The pause menu: Escape resumes, Q asks to quit. The game clock stands still."""
        self.log("pause", {"reason": reason}, time.perf_counter_ns())
        self.held.clear()
        while True:
            choice = self.wait_keys(
                ["The game is paused."],
                {pygame.K_ESCAPE: "resume", pygame.K_SPACE: "resume", pygame.K_q: "quit"},
                title="Paused",
                footer="ESC or SPACE = continue    Q = stop the session",
            )
            if choice == "resume":
                break
            if self.confirm_quit():
                raise QuitSession("quit from the pause menu")
        self.log("resume", {"reason": reason}, time.perf_counter_ns())
        self.run_pauses += 1

    def ask(self, question: str, probe: str, game_frame: pygame.Surface | None) -> dict[str, Any]:
        """A SoC probe: rating on the configured scale, with RT and the marker's path."""
        scale = self.cfg.scale
        lo, hi, step = (1, 7, 1) if scale == "1-7" else (0, 100, 5)
        value = (lo + hi) // 2
        path: list[list[float]] = [[0.0, float(value)]]
        target = self.agent.probe_answer(scale, probe) if self.agent.automatic else None
        shown_ns = time.perf_counter_ns()
        self.log("probe_shown", {"probe": probe, "question": question, "scale": scale}, shown_ns)
        frames = 0
        while True:
            if target is not None and frames >= 4 and frames % 2 == 0:
                _inject(
                    pygame.K_RETURN
                    if value == target
                    else (pygame.K_RIGHT if target > value else pygame.K_LEFT)
                )
            for ev in self.handle_events(in_level=False):
                t_ms = (time.perf_counter_ns() - shown_ns) / 1e6
                if ev.key in LEFT_KEYS:
                    value = max(lo, value - step)
                    path.append([t_ms, float(value)])
                elif ev.key in RIGHT_KEYS:
                    value = min(hi, value + step)
                    path.append([t_ms, float(value)])
                elif ev.key in (pygame.K_RETURN, pygame.K_KP_ENTER, pygame.K_SPACE):
                    self.held.clear()
                    self.run_probes += 1
                    return {
                        "rating": float(value),
                        "rt_ms": t_ms,
                        "marker_path": path,
                        "scale": scale,
                        "question": question,
                    }
            self._draw_probe(question, value, lo, hi, game_frame)
            self.flip()
            if frames == 3 and self.cfg.auto_screenshots:
                self.save_screenshot("probe")
            frames += 1

    def _draw_probe(
        self, question: str, value: int, lo: int, hi: int, game_frame: pygame.Surface | None
    ) -> None:
        self.screen.fill(BG)
        if game_frame is not None:
            dim = game_frame.copy()
            dim.fill((90, 90, 90), special_flags=pygame.BLEND_RGB_MULT)
            self.screen.blit(dim, (0, 110))
        panel = pygame.Rect(60, 180, 680, 240)
        pygame.draw.rect(self.screen, (20, 24, 48), panel, border_radius=12)
        pygame.draw.rect(self.screen, ACCENT, panel, 2, border_radius=12)
        img = self.font(30).render(question, True, TEXT)
        self.screen.blit(img, (400 - img.get_width() // 2, 205))
        x0, x1, y = 130, 670, 320
        pygame.draw.line(self.screen, TEXT, (x0, y), (x1, y), 3)
        if hi - lo <= 10:
            for v in range(lo, hi + 1):
                x = x0 + (x1 - x0) * (v - lo) / (hi - lo)
                pygame.draw.line(self.screen, TEXT, (x, y - 10), (x, y + 10), 2)
                lab = self.font(28).render(str(v), True, TEXT)
                self.screen.blit(lab, (x - lab.get_width() / 2, y + 16))
        x = x0 + (x1 - x0) * (value - lo) / (hi - lo)
        pygame.draw.circle(self.screen, ACCENT, (x, y), 13)
        for text, px in (("no control", x0), ("full control", x1)):
            lab = self.font(24).render(text, True, TEXT)
            self.screen.blit(lab, (px - lab.get_width() / 2, y - 45))
        val = self.font(32).render(str(value), True, ACCENT)
        self.screen.blit(val, (400 - val.get_width() / 2, 375))
        hint = self.font(24).render(
            "left / right arrow keys to move, ENTER to confirm", True, (170, 170, 170)
        )
        self.screen.blit(hint, (400 - hint.get_width() / 2, 440))
        self.pilot_marker()

    def countdown(self, game_frame: pygame.Surface) -> None:
        """1 s before the game resumes, so the answer key press is not steering.

        Unpaced (``--fast``) there is nobody to read it: the key state is cleared only.
        """
        start = time.perf_counter() - (0.0 if self.cfg.paced else 1.0)
        while (left := 1.0 - (time.perf_counter() - start)) > 0:
            self.handle_events(in_level=False)
            self.screen.fill(BG)
            self.screen.blit(game_frame, (0, 110))
            img = self.font(60).render(f"{math.ceil(left * 3) / 3:.1f}", True, ACCENT)
            self.screen.blit(img, (400 - img.get_width() // 2, 260))
            self.pilot_marker()
            self.flip()
        self.held.clear()
