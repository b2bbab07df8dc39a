"""Rendering a recorded run: PNG frames of the game view with inputs and SoC, and a video.

``soclab replay RUN_ID --render DIR`` (docs/design.md §7, §8). The frames are the
shared game view (:class:`levels.render.Renderer`) with a strip below for the
steering input and, where a model is involved, its LL and HL SoC. The video is
written with imageio and its ffmpeg plug-in, the optional extra ``video``
(``pip install "soclab[video]"``, which brings an ffmpeg binary along), or with an
``ffmpeg`` on the PATH. Without either, the PNG frames are still written and the
result says how to get a video (:data:`VIDEO_HINT`).
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from soclab.common.clock import TICK_HZ
from soclab.common.errors import BadInput
from soclab.levels.level import Level

#: What to do when no video writer is available.
VIDEO_HINT = (
    'no video: install the optional extra with `pip install "soclab[video]"` '
    "(imageio with its ffmpeg binary) or put ffmpeg on the PATH"
)


def find_video_writer() -> str | None:
    """``imageio`` (with imageio-ffmpeg), else ``ffmpeg`` on the PATH, else None."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401 - imageio alone cannot write mp4

        return "imageio"
    except ImportError:
        pass
    if shutil.which("ffmpeg"):
        return "ffmpeg"
    return None


def render_run(
    level: Level,
    frames: Mapping[str, np.ndarray],
    out_dir: str | Path,
    *,
    every: int = 6,
    traces: Mapping[str, np.ndarray] | None = None,
    label: str = "",
    video: bool = True,
) -> dict[str, Any]:
    """Write every ``every``-th tick as a PNG (and a video if imageio or ffmpeg is available).

    Each image is the shared game view (:class:`levels.render.Renderer`) with a
    strip below: the steering input as a bar (left/right), and — when ``traces``
    holds ``ll_soc``/``hl_soc`` — the LL (cyan) and HL (magenta) SoC of the last
    4 s as lines, with the current values as bars.
    """
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import pygame
    from soclab.levels.render import Renderer

    if every < 1:
        raise BadInput(f"--every {every}: must be >= 1")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--render {out}: cannot create the directory: {exc}") from None
    if not pygame.font.get_init():
        pygame.font.init()
    renderer = Renderer(level, hud=True)
    w, h = renderer.size
    strip = 90
    canvas = pygame.Surface((w, h + strip))
    font = pygame.font.Font(None, 18)
    n = int(frames["tick"].size)
    crash_ticks = np.flatnonzero(frames["crash"].astype(bool))
    ll = None if traces is None else np.asarray(traces.get("ll_soc"), dtype=float)
    hl = (
        None
        if traces is None or traces.get("hl_soc") is None
        else np.asarray(traces["hl_soc"], dtype=float)
    )
    paths: list[str] = []
    window = 240
    for i in range(0, n, every):
        crashes = int(np.searchsorted(crash_ticks, i, side="right"))
        flash = bool(crash_ticks.size and np.any((i - crash_ticks >= 0) & (i - crash_ticks < 12)))
        view = renderer.draw(
            float(frames["x"][i]),
            float(frames["y"][i]),
            crashes=crashes,
            crash_flash=flash,
            suspended=bool(frames["suspended"][i]),
            tick=int(frames["tick"][i]),
            text=f"{label} t={float(frames['t'][i]):.2f}s".strip(),
        )
        canvas.fill((12, 12, 20))
        canvas.blit(view, (0, 0))
        y0 = h + 8
        # steering input: a bar to the left or right of the centre
        u = int(frames["input"][i])
        cx = 60
        pygame.draw.rect(canvas, (60, 60, 70), (cx - 40, y0, 80, 14), 1)
        if u:
            pygame.draw.rect(canvas, (240, 200, 60), (cx if u > 0 else cx - 38, y0 + 2, 38, 10))
        canvas.blit(font.render("input", True, (200, 200, 200)), (cx - 40, y0 + 18))
        if ll is not None and ll.size:
            lo = max(0, i - window)
            x_left, x_right, top, bot = 130, w - 70, y0, y0 + strip - 28
            pygame.draw.rect(canvas, (40, 40, 52), (x_left, top, x_right - x_left, bot - top), 1)
            for series, colour in ((ll, (80, 220, 240)), (hl, (230, 90, 220))):
                if series is None or np.all(np.isnan(series[lo : i + 1])):
                    continue
                seg = series[lo : i + 1]
                xs = (
                    x_left
                    + (np.arange(seg.size) + (window - (i - lo))) * (x_right - x_left) / window
                )
                ys = bot - np.nan_to_num(seg, nan=0.0) * (bot - top)
                if seg.size > 1:
                    pygame.draw.lines(canvas, colour, False, list(zip(xs, ys, strict=True)), 2)
            for j, (name, series, colour) in enumerate(
                (("LL", ll, (80, 220, 240)), ("HL", hl, (230, 90, 220)))
            ):
                if series is None or np.isnan(series[i]):
                    continue
                bx = w - 60 + j * 28
                hgt = float(series[i]) * (bot - top)
                pygame.draw.rect(canvas, colour, (bx, bot - hgt, 18, hgt))
                canvas.blit(font.render(name, True, colour), (bx, bot + 2))
        path = out / f"frame_{int(frames['tick'][i]):05d}.png"
        pygame.image.save(canvas, str(path))
        paths.append(str(path))
    info: dict[str, Any] = {
        "dir": str(out),
        "png_frames": len(paths),
        "every": every,
        "video": None,
    }
    writer = find_video_writer() if video else None
    fps = max(1, round(TICK_HZ / every))
    if not video:
        info["video_note"] = "video not requested"
    elif writer is None:
        info["video_note"] = VIDEO_HINT
    elif paths:
        target = out / "replay.mp4"
        try:
            if writer == "imageio":
                import imageio.v2 as imageio

                with imageio.get_writer(str(target), fps=fps) as wr:
                    for p in paths:
                        wr.append_data(imageio.imread(p))
            else:
                subprocess.run(
                    [
                        "ffmpeg",
                        "-y",
                        "-loglevel",
                        "error",
                        "-framerate",
                        str(fps),
                        "-pattern_type",
                        "glob",
                        "-i",
                        str(out / "frame_*.png"),
                        "-pix_fmt",
                        "yuv420p",
                        "-vf",
                        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                        str(target),
                    ],
                    check=True,
                    capture_output=True,
                    timeout=600,
                )
            info["video"] = str(target)
        except Exception as exc:  # noqa: BLE001 - a video is a convenience; PNGs are written
            info["video_note"] = f"video skipped: {writer} failed: {exc}"
    return info
