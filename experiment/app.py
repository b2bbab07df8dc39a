"""The participant app's level loop: one level played at a fixed 60 Hz tick.

Timing works like an experiment program, not like a game loop: the game clock is a
fixed 60 Hz tick (docs/design.md §1) fed by a real-time accumulator, so rendering
never speeds up or slows down the game. Each rendered frame's interval is recorded;
one longer than 1.2 refresh periods counts as dropped. Keys are sampled at every
tick from the app's own key state (:mod:`soclab.experiment.screens`). Unpaced
(``--fast``, simulated participants only) the ticks run as fast as the machine allows,
and the window shows at most one of them per refresh period: drawing every tick
would cost more than playing it.

The app is three layers, one job each: :mod:`~soclab.experiment.display` (the
window, frame pacing, text drawing), :mod:`~soclab.experiment.screens` (input and
the screens between ticks: text pages, quit, pause, probes) and this module (the
tick loop driving the engine's ``step``, the same step the model uses).

Data safety: the session is opened in the database before the first level, every
tick's frame and every event goes to the recorder at once (a writer thread flushes
at least twice a second), and each level is closed in the database as soon as it
ends. Quitting, a crash of the program or a kill loses at most the last flush; a
signal (SIGINT, SIGTERM, SIGHUP) unwinds through the session, which marks the run
and session aborted (:mod:`soclab.experiment.session`).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pygame
from soclab.common import signals
from soclab.common.clock import DT
from soclab.experiment.display import ACCENT, BG, TEXT, AppConfig, Display
from soclab.experiment.rows import (
    LEVEL_QUESTION,
    QUESTION,
    frame_row,
    model_frame_row,
    probe_record,
)
from soclab.experiment.screens import QuitSession, Screens
from soclab.experiment.study_plan import LEVEL_END
from soclab.levels.level import Level
from soclab.levels.render import Renderer
from soclab.levels.study import END_OF_TRIAL
from soclab.model.run_loop import LevelRun, judgement_event

__all__ = [
    "ACCENT",
    "BG",
    "LEVEL_QUESTION",
    "QUESTION",
    "TEXT",
    "App",
    "AppConfig",
    "Display",
    "QuitSession",
    "RunStats",
]

DROP_FACTOR = 1.2
MAX_CATCH_UP_TICKS = 6
#: Event keys stored in the event row's own columns, not in its payload.
_NOT_PAYLOAD = ("kind", "tick")


@dataclass
class RunStats:
    """Per-run timing and outcome, stored as the run's summary."""

    intervals_ms: list[float] = field(default_factory=list)
    dropped: int = 0
    crashes: int = 0
    probes: int = 0
    pauses: int = 0
    ticks: int = 0
    #: The level ended by its time limit, not at its end (truncated).
    time_limit: bool = False
    #: Played at 60 Hz (False: ``--fast``; the frame timing then measures nothing).
    paced: bool = True

    def summary(self, refresh_hz: float) -> dict[str, Any]:
        """The run's outcome; frame timing only when paced (unpaced it measures nothing)."""
        iv = np.array(self.intervals_ms) if self.intervals_ms else np.zeros(1)
        outcome = {
            "crashes": self.crashes,
            "ticks": self.ticks,
            "time_limit": self.time_limit,
            "paced": self.paced,
            "probes": self.probes,
            "pauses": self.pauses,
            "frames": len(self.intervals_ms),
        }
        if not self.paced:
            return outcome
        return outcome | {
            "dropped_frames": self.dropped,
            "dropped_fraction": self.dropped / max(1, len(self.intervals_ms)),
            "refresh_hz": refresh_hz,
            "frame_interval_ms_mean": float(iv.mean()),
            "frame_interval_ms_p99": float(np.percentile(iv, 99)),
            "frame_interval_ms_max": float(iv.max()),
            "frame_intervals_ms": [round(float(v), 3) for v in self.intervals_ms],
        }


class App(Screens):
    """The window, the screens, and the level loop: plays levels through the engine."""

    def __init__(self, config: AppConfig, agent, recorder, texts) -> None:
        super().__init__(config, agent, recorder, texts)
        self._stats = RunStats()

    def run_summary(self) -> dict[str, Any]:
        """The current run's summary so far (also of a run that was stopped)."""
        self._stats.probes, self._stats.pauses = self.run_probes, self.run_pauses
        return self._stats.summary(self.refresh_hz)

    # ------------------------------------------------------------ a level
    def play_level(
        self, level: Level, run_id: int, seed: int, label: str, end_probe: str | None = LEVEL_END
    ) -> RunStats:
        """Play one level to its end; frames and events go to the recorder as they happen.

        ``end_probe``: the name of the question about the whole level asked when it
        ends, by reaching its end or by its time limit (None: no question). A level
        probe of the same name at the level end (a study's ``after_trial``) is that
        question, so it is asked there once, not also as a momentary probe.
        """
        if not self.cfg.paced:  # no frame timing to protect: the collector may run
            return self._play_level(level, run_id, seed, label, end_probe)
        # No garbage-collector pauses inside a paced level: collect between levels instead.
        gc.collect()
        gc.disable()
        try:
            return self._play_level(level, run_id, seed, label, end_probe)
        finally:
            gc.enable()

    def _play_level(
        self, level: Level, run_id: int, seed: int, label: str, end_probe: str | None
    ) -> RunStats:
        self.run_id = run_id
        self.tick = 0
        self._stats = stats = RunStats(paced=self.cfg.paced)
        self.run_probes = self.run_pauses = 0
        renderer = Renderer(level, hud=True)
        run = LevelRun(level, [seed], self.agent.model(level, seed))
        engine = run.engine
        self.agent.level_started(run, seed)
        self.held.clear()
        pygame.event.clear()
        self.log("level_start", {"level": level.id, "seed": seed}, time.perf_counter_ns())
        flash_until = -1
        next_periodic = self.cfg.probe_every
        shot_taken: set[str] = set()
        acc = 0.0
        last = time.perf_counter()
        self.restart_pacing()
        game_frame = renderer.draw(float(engine.x[0]), float(engine.y[0]), tick=0)
        done = False
        while not done:
            signals.checkpoint()  # a signal is raised here if it could not be at once
            self.handle_events(in_level=True)
            now = time.perf_counter()
            # Unpaced (--fast): one tick per pass, whatever the time it took.
            acc += now - last if self.cfg.paced else DT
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
                    self.agent.steer(run.obs, self.held)
                    self.handle_events(in_level=True)
                res = run.step([self.steering_input()])
                self.tick = res.tick
                self.rec.record_frames(run_id, **frame_row(res))
                if run.agent is not None:
                    internals = model_frame_row(run.agent.internals())
                    self.rec.record_model_frames(run_id, tick=res.tick, **internals)
                    for _, ev in run.model_events():
                        self.log(ev["kind"], {k: v for k, v in ev.items() if k not in _NOT_PAYLOAD})
                for ev in res.events(0):
                    kind = ev.pop("kind")
                    if kind != "probe_due":
                        self.log(kind, ev)
                if res.crash[0]:
                    flash_until = res.tick + 12
                stats.ticks = res.tick
                done = bool(res.terminated[0] or res.truncated[0])
                stats.time_limit = bool(res.truncated[0])
                due = []
                if res.probe[0] >= 0:
                    name = level.probes[int(res.probe[0])].name
                    if not name == end_probe == END_OF_TRIAL:  # asked once, below
                        due.append(name)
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
                    self.restart_pacing()
            if not (self.cfg.paced or done or self.frame_due()):
                continue  # unpaced: the window shows at most one frame per refresh
            game_frame = renderer.draw(
                float(engine.x[0]),
                float(engine.y[0]),
                crashes=int(engine.crashes[0]),
                crash_flash=self.tick < flash_until,
                suspended=bool(run.obs.suspended[0]),
                tick=self.tick,
                text=label,
            )
            self.screen.fill(BG)
            self.screen.blit(game_frame, (0, 110))
            self.pilot_marker()
            interval = self.flip()
            if self.tick > 1:
                stats.intervals_ms.append(interval)
                if self.cfg.paced and interval > DROP_FACTOR * 1000.0 / self.refresh_hz:
                    stats.dropped += 1
                    self.log("dropped_frame", {"interval_ms": round(interval, 3)})
            if self.cfg.auto_screenshots:
                obs = run.obs
                marker_in_view = bool((obs.marker[0][obs.rows_dy <= 200] > 0).any())
                for tag, cond in (("gameplay", self.tick >= 150), ("marked_zone", marker_in_view)):
                    if cond and tag not in shot_taken:
                        shot_taken.add(tag)
                        self.save_screenshot(f"{level.id}_{tag}")
        stats.crashes = int(engine.crashes[0])
        self.log("level_end", {"crashes": stats.crashes}, time.perf_counter_ns())
        if end_probe is not None:
            answer = self.ask(LEVEL_QUESTION, end_probe, game_frame)
            self._record_probe(run_id, self.tick, end_probe, answer)
        stats.probes, stats.pauses = self.run_probes, self.run_pauses
        return stats

    def _record_probe(self, run_id: int, tick: int, probe: str, answer: dict[str, Any]) -> None:
        """Store a probe's rating; a model's also with its raw SoC and its judgement event."""
        shown = {k: answer[k] for k in ("question", "scale", "rating", "rt_ms", "marker_path")}
        model = self.agent.last_probe
        if model is None:
            self.rec.record_probe(run_id, tick=tick, probe=probe, respondent="human", **shown)
            return
        self.agent.last_probe = None
        self.rec.record_probe(run_id, **(probe_record(model) | shown))
        ev = judgement_event(model)
        self.log(ev["kind"], {k: v for k, v in ev.items() if k not in _NOT_PAYLOAD})
