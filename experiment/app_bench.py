"""Frame timing of the participant app: 60 s of headless play with recording.

``soclab bench`` runs the real app loop (the bot steering by injected key events,
every tick recorded to a temporary SQLite database) on the SDL dummy driver and
reports the frame-interval statistics and the dropped-frame fraction (target
< 0.5 %). Without a display there is no vsync, so this measures the app's own
pacing and its per-frame work; on a lab machine the same figures are stored with
every run (``run.summary``).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def long_level(seconds: float):
    """A plain level lasting ``seconds``, with a marked drift and a few obstacles to render."""
    from soclab.levels.format import parse_level

    length = 60 + 180 * seconds
    obstacles = [
        {"x": float(x), "y": float(y), "r": 25.0}
        for y, x in zip(np.arange(900, length - 300, 1400), [300, 400, 500] * 100, strict=False)
    ]
    return parse_level(
        {
            "level": {"id": "bench_long", "length": float(length)},
            "walls": {
                "left": [[250, 0], [250, float(length)]],
                "right": [[550, 0], [550, float(length)]],
            },
            "obstacles": obstacles,
            "drift": [
                {
                    "y0": 400.0,
                    "y1": float(length - 200),
                    "kind": "stochastic",
                    "strength": [30, 90],
                    "marker": "purple",
                }
            ],
        },
        "<bench>",
    )


def bench_app(seconds: float = 60.0) -> dict:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import pygame
    from soclab.data.recorder import Recorder
    from soclab.experiment.agents import BotAgent
    from soclab.experiment.app import App
    from soclab.experiment.display import AppConfig
    from soclab.experiment.texts import ParticipantTexts

    level = long_level(seconds)
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(f"sqlite:///{Path(tmp) / 'bench.sqlite'}")
        try:
            sid = rec.start_session(
                participant_code="BENCH01",
                kind="human",
                mode="pilot",
                master_seed=1,
                level_order=[level.id],
            )
            app = App(AppConfig(pilot=True), BotAgent(1), rec, ParticipantTexts.load())
            app.open("soclab bench")
            rid = rec.start_run(
                sid, level_id=level.id, level_hash=level.content_hash, seed=1, order=0
            )
            stats = app.play_level(level, rid, 1, "bench")
            summary = stats.summary(app.refresh_hz)
            rec.end_run(rid, status="completed", summary=summary)
            rec.end_session(sid, status="completed")
        finally:
            rec.close()
            pygame.display.quit()
    return {
        "app_seconds_played": seconds,
        "app_frames": summary["frames"],
        "app_frame_interval_ms_mean": round(summary["frame_interval_ms_mean"], 3),
        "app_frame_interval_ms_p99": round(summary["frame_interval_ms_p99"], 3),
        "app_frame_interval_ms_max": round(summary["frame_interval_ms_max"], 3),
        "app_dropped_frames": summary["dropped_frames"],
        "app_dropped_percent": round(100 * summary["dropped_fraction"], 3),
        "app_dropped_target_percent": 0.5,
        "app_video_driver": "dummy (no vsync: the app paces itself)",
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_app(), indent=2))
