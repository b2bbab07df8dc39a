"""The participant app: one study session in a pygame window.

Timing works like an experiment program, not like a game loop: the game clock is a
fixed 60 Hz tick (SPEC §1) fed by a real-time accumulator, so rendering never speeds
up or slows down the game. Each rendered frame's interval is recorded; one longer
than 1.2 refresh periods counts as dropped. Keys are sampled at every tick from the
app's own key state, built from KEYDOWN/KEYUP events stamped with
``time.perf_counter_ns()`` the moment they are read.

Data safety: the session is opened in the database before the first level, every
tick's frame and every event goes to the recorder at once (a writer thread flushes
at least twice a second), and each level is closed in the database as soon as it
ends. Quitting, a crash of the program or a kill loses at most the last flush.
"""

from __future__ import annotations

import gc
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pygame
from soclab.experiment.agents import LEFT_KEYS, RIGHT_KEYS
from soclab.experiment.texts import ParticipantTexts
from soclab.levels.engine import DT, Engine
from soclab.levels.format import Level
from soclab.levels.render import Renderer

QUESTION = "How much control did you feel over the spaceship just now?"
LEVEL_QUESTION = "How much control did you feel over the spaceship in this level?"
DROP_FACTOR = 1.2
MAX_CATCH_UP_TICKS = 6
BG = (8, 10, 24)
TEXT = (230, 230, 230)
ACCENT = (255, 200, 60)


class QuitSession(Exception):
    """The participant (or experimenter) confirmed quitting; data stay recorded."""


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


@dataclass
class RunStats:
    """Per-run timing and outcome, stored as the run's summary."""

    intervals_ms: list[float] = field(default_factory=list)
    dropped: int = 0
    crashes: int = 0
    probes: int = 0
    pauses: int = 0
    ticks: int = 0

    def summary(self, refresh_hz: float) -> dict[str, Any]:
        iv = np.array(self.intervals_ms) if self.intervals_ms else np.zeros(1)
        return {
            "crashes": self.crashes,
            "ticks": self.ticks,
            "probes": self.probes,
            "pauses": self.pauses,
            "frames": len(self.intervals_ms),
            "dropped_frames": self.dropped,
            "dropped_fraction": self.dropped / max(1, len(self.intervals_ms)),
            "refresh_hz": refresh_hz,
            "frame_interval_ms_mean": float(iv.mean()),
            "frame_interval_ms_p99": float(np.percentile(iv, 99)),
            "frame_interval_ms_max": float(iv.max()),
            "frame_intervals_ms": [round(float(v), 3) for v in self.intervals_ms],
        }


class App:
    """Owns the window, the key state and the screens; plays levels through the engine."""

    def __init__(self, config: AppConfig, agent, recorder, texts: ParticipantTexts) -> None:
        self.cfg = config
        self.agent = agent
        self.rec = recorder
        self.texts = texts
        self.held: set[int] = set()
        self.run_id: int | None = None
        self.tick = 0
        self.surface: pygame.Surface | None = None
        self.refresh_hz = 60.0
        self.vsync = False
        self._last_flip = time.perf_counter()
        self._font_cache: dict[int, pygame.font.Font] = {}
        self._shots = 0
        self._stats = RunStats()

    # ------------------------------------------------------------ window
    def open(self, title: str) -> dict[str, Any]:
        """Open the window and measure the display's refresh; returns display info."""
        # The window's X11 class is "soclab", so lab scripts (and our Xvfb test) find it
        # with `xdotool search --class soclab`.
        os.environ["SDL_VIDEO_X11_WMCLASS"] = "soclab"  # pygame sets argv[0] on import
        pygame.display.init()
        pygame.font.init()
        size = (800, 600)
        # SCALED lets SDL fit the 800x600 logical screen to any display; the dummy
        # driver (tests, benchmarks) has no renderer to scale with.
        flags = 0 if pygame.display.get_driver() == "dummy" else pygame.SCALED
        if self.cfg.fullscreen:
            flags |= pygame.FULLSCREEN
        try:
            self.screen = pygame.display.set_mode(size, flags, vsync=1)
        except pygame.error:
            self.screen = pygame.display.set_mode(size, flags)
        pygame.display.set_caption(title)
        pygame.key.set_repeat()  # no auto-repeat: one KEYDOWN per press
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

    def flip(self) -> float:
        """Show the frame; pace to the refresh when the display does not. Returns the interval in ms.

        Without vsync, frames follow a fixed schedule of deadlines one period apart
        (not "one period after the last flip"), so the time spent drawing and
        flipping does not stretch every interval.
        """
        period = 1.0 / self.refresh_hz
        if not self.vsync:
            now = time.perf_counter()
            self._deadline = max(getattr(self, "_deadline", now) + period, now - period)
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
        if self.cfg.screenshot_dir is None:
            return None
        self.cfg.screenshot_dir.mkdir(parents=True, exist_ok=True)
        self._shots += 1
        path = self.cfg.screenshot_dir / f"{self._shots:03d}_{name}.png"
        pygame.image.save(self.screen, str(path))
        return path

    # ------------------------------------------------------------ events
    def log(self, kind: str, payload: dict | None = None, t_ns: int | None = None) -> None:
        if self.run_id is not None:
            self.rec.record_event(self.run_id, self.tick, kind, payload=payload, t_ns=t_ns)

    def handle_events(self, in_level: bool) -> list[pygame.event.Event]:
        """Read all pending events: key state, logging, pause on Escape or focus loss."""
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
        self._pilot_marker()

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

    def _pilot_marker(self) -> None:
        if self.cfg.pilot:
            img = self.font(24).render("PILOT", True, (255, 80, 80))
            self.screen.blit(img, (800 - img.get_width() - 10, 8))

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
                key = next(k for k, v in accept.items() if v == auto)
                pygame.event.post(
                    pygame.event.Event(
                        pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0, injected=True
                    )
                )
            for ev in self.handle_events(in_level=False):
                if ready and ev.key in accept:
                    return accept[ev.key]
            self.draw_text(lines, title=title, footer=footer if ready else None)
            self.flip()
            if frames == 2 and shot and self.cfg.auto_screenshots:
                self.save_screenshot(shot)
            frames += 1

    def confirm_quit(self) -> bool:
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
        self._stats.pauses += 1

    def ask(self, question: str, probe: str, game_frame: pygame.Surface | None) -> dict[str, Any]:
        """A SoC probe: rating on the configured scale, with RT and the marker's path."""
        scale = self.cfg.scale
        lo, hi, step = (1, 7, 1) if scale == "1-7" else (0, 100, 5)
        value = (lo + hi) // 2
        path: list[list[float]] = [[0.0, float(value)]]
        target = self.agent.probe_answer(scale) if self.agent.automatic else None
        shown_ns = time.perf_counter_ns()
        self.log("probe_shown", {"probe": probe, "question": question, "scale": scale}, shown_ns)
        frames = 0
        while True:
            if target is not None and frames >= 4 and frames % 2 == 0:
                key = (
                    pygame.K_RETURN
                    if value == target
                    else (pygame.K_RIGHT if target > value else pygame.K_LEFT)
                )
                pygame.event.post(
                    pygame.event.Event(
                        pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0, injected=True
                    )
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
                    self._stats.probes += 1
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
        self._pilot_marker()

    def countdown(self, game_frame: pygame.Surface) -> None:
        """1 s before the game resumes, so the answer key press is not steering."""
        start = time.perf_counter()
        while (left := 1.0 - (time.perf_counter() - start)) > 0:
            self.handle_events(in_level=False)
            self.screen.fill(BG)
            self.screen.blit(game_frame, (0, 110))
            img = self.font(60).render(f"{math.ceil(left * 3) / 3:.1f}", True, ACCENT)
            self.screen.blit(img, (400 - img.get_width() // 2, 260))
            self._pilot_marker()
            self.flip()
        self.held.clear()

    # ------------------------------------------------------------ a level
    def play_level(self, level: Level, run_id: int, seed: int, label: str) -> RunStats:
        """Play one level to its end; frames and events go to the recorder as they happen."""
        # No garbage-collector pauses inside a level: collect between levels instead.
        gc.collect()
        gc.disable()
        try:
            return self._play_level(level, run_id, seed, label)
        finally:
            gc.enable()

    def _play_level(self, level: Level, run_id: int, seed: int, label: str) -> RunStats:
        self.run_id = run_id
        self.tick = 0
        self._stats = stats = RunStats()
        renderer = Renderer(level, hud=True)
        engine = Engine(level, 1)
        obs = engine.reset([seed])
        self.agent.level_started(level, seed)
        self.held.clear()
        pygame.event.clear()
        self.log("level_start", {"level": level.id, "seed": seed}, time.perf_counter_ns())
        flash_until = -1
        next_periodic = self.cfg.probe_every
        shot_taken: set[str] = set()
        acc = 0.0
        last = time.perf_counter()
        self._last_flip = self._deadline = last
        game_frame = renderer.draw(float(engine.x[0]), float(engine.y[0]), tick=0)
        done = False
        while not done:
            self.handle_events(in_level=True)
            now = time.perf_counter()
            acc += now - last
            last = now
            ticks_now = 0
            while acc >= DT and not done:
                acc -= DT
                ticks_now += 1
                if ticks_now > MAX_CATCH_UP_TICKS:  # a long stall: do not race to catch up
                    self.log("stall", {"skipped_s": acc})
                    acc = 0.0
                    break
                if self.agent.automatic:
                    # A simulated participant decides once per tick, from this tick's
                    # view, and its key events pass through the queue like real ones.
                    self.agent.steer(obs, self.held)
                    self.handle_events(in_level=True)
                u = self.steering_input()
                res = engine.step([u])
                self.tick = res.tick
                obs = engine.observe()
                self.rec.record_frames(
                    run_id,
                    tick=res.tick,
                    t=res.t,
                    x=float(res.x[0]),
                    y=float(res.y[0]),
                    input=u,
                    drift=float(res.drift[0]),
                    crash=bool(res.crashed[0]),
                    suspended=bool(res.suspended[0]),
                )
                model_state = self.agent.internals()
                if model_state is not None:
                    self.rec.record_model_frames(run_id, tick=res.tick, **model_state)
                for ev in self.agent.model_events():
                    self.log(ev.pop("kind"), ev)
                for ev in res.events(0):
                    kind = ev.pop("kind")
                    if kind != "probe_due":
                        self.log(kind, ev)
                if res.crashed[0]:
                    flash_until = res.tick + 12
                stats.ticks = res.tick
                done = bool(res.terminated[0] or res.truncated[0])
                due = []
                if res.probe[0] >= 0:
                    due.append(level.probes[int(res.probe[0])].name)
                if next_periodic is not None and res.t >= next_periodic:
                    due.append(f"every_{self.cfg.probe_every:g}s")
                    next_periodic += self.cfg.probe_every
                for name in due:
                    game_frame = renderer.draw(
                        float(engine.x[0]),
                        float(engine.y[0]),
                        crashes=int(engine.crashes[0]),
                        tick=res.tick,
                    )
                    answer = self.ask(QUESTION, name, game_frame)
                    self._record_probe(run_id, res.tick, name, answer)
                    self.countdown(game_frame)
                    last = time.perf_counter()
                    acc = 0.0
                    self._last_flip = self._deadline = last
            game_frame = renderer.draw(
                float(engine.x[0]),
                float(engine.y[0]),
                crashes=int(engine.crashes[0]),
                crash_flash=self.tick < flash_until,
                suspended=bool(obs.suspended[0]),
                tick=self.tick,
                text=label,
            )
            self.screen.fill(BG)
            self.screen.blit(game_frame, (0, 110))
            self._pilot_marker()
            interval = self.flip()
            if self.tick > 1:
                stats.intervals_ms.append(interval)
                if interval > DROP_FACTOR * 1000.0 / self.refresh_hz:
                    stats.dropped += 1
                    self.log("dropped_frame", {"interval_ms": round(interval, 3)})
            if self.cfg.auto_screenshots:
                marker_in_view = bool((obs.marker[0][obs.rows_dy <= 200] > 0).any())
                for tag, cond in (("gameplay", self.tick >= 150), ("marked_zone", marker_in_view)):
                    if cond and tag not in shot_taken:
                        shot_taken.add(tag)
                        self.save_screenshot(f"{level.id}_{tag}")
        stats.crashes = int(engine.crashes[0])
        self.log("level_end", {"crashes": stats.crashes}, time.perf_counter_ns())
        answer = self.ask(LEVEL_QUESTION, "level_end", game_frame)
        self._record_probe(run_id, self.tick, "level_end", answer)
        return stats

    def _record_probe(self, run_id: int, tick: int, probe: str, answer: dict[str, Any]) -> None:
        soc = self.agent.last_probe or {}  # the model's raw LL/HL SoC with its answer (SPEC §4.6)
        self.rec.record_probe(
            run_id,
            tick=tick,
            probe=probe,
            question=answer["question"],
            scale=answer["scale"],
            rating=answer["rating"],
            rt_ms=answer["rt_ms"],
            respondent="human" if self.agent.name != "model" else "model",
            marker_path=answer["marker_path"],
            ll_soc=soc.get("ll_soc"),
            hl_soc=soc.get("hl_soc"),
        )
