"""Marks that keep a figure honest: a bar of height 0 says so, a legend covers no point."""

from __future__ import annotations

from typing import Any

import numpy as np


def label_empty_bars(ax: Any, xs: np.ndarray, means: list[float], colour: str) -> None:
    """Say "0" over a bar of height zero and "n/a" where there is no value, so an
    invisible bar is never read as a missing one (or the other way round)."""
    for xi, m in zip(xs, means, strict=True):
        if not np.isfinite(m) or m == 0:
            ax.annotate(
                "0" if np.isfinite(m) else "n/a",
                (xi, 0),
                xytext=(0, 2),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=7,
                color=colour,
                fontweight="bold",
            )


def room_for_legend(ax: Any, lo: float, data_top: float = 1.0, band: float = 0.2) -> None:
    """Y limits from ``lo`` with the top ``band`` of the axes above ``data_top``.

    SoC never exceeds 1, so a legend in that band (``loc="upper ..."``) can cover no
    point, whatever the values; the ticks stop at ``data_top``.
    """
    top = (data_top - band * lo) / (1.0 - band)
    ticks = [t for t in ax.get_yticks() if lo - 1e-9 <= t <= data_top + 1e-9]
    ax.set_ylim(lo, top)
    ax.set_yticks(ticks)
