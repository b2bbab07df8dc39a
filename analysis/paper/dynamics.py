"""The paper study's example SoC dynamics figure (matplotlib, Agg backend).

:func:`dynamics_figure`: LL and HL SoC over time with the CCL threshold, strategy
changes (the shared input measure), the CCL's strategy selections, crashes and the
drift zone, above the ship's lateral path with walls and obstacles; one panel per
example run. :mod:`analysis.paper.figures` names and writes it beside the results
figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from soclab.analysis.paper.constants import setting_key, setting_label  # noqa: E402
from soclab.common.clock import DT  # noqa: E402

LL_COLOUR = "#1f77b4"
HL_COLOUR = "#ff7f0e"


def _intervals(mask: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """Time intervals where ``mask`` is True."""
    out = []
    m = np.concatenate([[False], mask, [False]])
    d = np.diff(m.astype(int))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        out.append((t[a] - DT, t[b - 1]))
    return out


def _zone_text(z: Any) -> str:
    """A drift zone in words: marker, strength and direction."""
    if z.kind == "stochastic":
        what = f"stochastic {z.strength_min:g}–{z.strength_max:g} px/s"
    else:
        what = f"{z.strength_min:g} px/s {'right' if z.direction > 0 else 'left'}"
    return f"{z.marker}, {what}" if z.marker else what


def _dynamics_panel(ax: Any, ax_x: Any, ex: Any) -> None:
    res = ex.result
    n = int(res.ticks[0])
    t = np.arange(1, n + 1) * DT
    tr = {k: v[:n, 0] for k, v in res.traces.items()}
    fr = {k: v[:n, 0] for k, v in res.frames.items()}
    level = ex.level
    thr = ex.params.threshold
    marked = any(z.marker for z in level.drift)
    zone_label = (
        ("marked drift (" if marked else "hidden (unmarked) drift (")
        + ", ".join(_zone_text(z) for z in level.drift)
        + ")"
    )
    for i, (a, b) in enumerate(_intervals(fr["drift"] != 0, t)):
        for axis in (ax, ax_x):
            axis.axvspan(
                a,
                b,
                color="gold" if marked else "0.85",
                alpha=0.25 if marked else 0.5,
                lw=0,
                label=zone_label if (i == 0 and axis is ax) else None,
            )
    ax.plot(t, tr["ll_soc"], color=LL_COLOUR, lw=1.3, label="LL SoC")
    ax.step(t, tr["hl_soc"], where="post", color=HL_COLOUR, lw=1.6, label="HL SoC")
    ax.axhline(thr, color="black", ls="--", lw=1, label=f"CCL threshold ({thr:g})")
    if not len(ex.change_times):
        ax.plot([], [], color="green", ls=":", label="strategy change (input measure): none")
    for i, tc in enumerate(ex.change_times):
        for axis in (ax, ax_x):
            axis.axvline(
                tc, color="green", ls=":", lw=1.4,
                label="strategy change (input measure)" if (i == 0 and axis is ax) else None,
            )  # fmt: skip
    for i, sel in enumerate(res.selections[0]):
        ts = sel["tick"] * DT
        ax.plot(
            ts, 1.06, "v", color="purple", ms=6, label="CCL selects a strategy" if i == 0 else None
        )
        ax.text(ts, 1.1, sel["strategy"], rotation=90, fontsize=7, ha="center", va="bottom")
    crash_t = t[fr["crash"].astype(bool)]
    for i, tc in enumerate(crash_t):
        ax.plot(tc, 0.02, "X", color="red", ms=10, label="crash" if i == 0 else None)
        ax_x.axvline(tc, color="red", lw=1.2)
    ax.set_ylim(-0.05, 1.32)
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.set_ylabel("SoC")
    ax.grid(alpha=0.25)
    n_crash = int(res.crashes[0])
    ax.set_title(
        f"({ex.panel}) {level.title} ({level.id}); full model {ex.condition}; "
        f"{n_crash} crash{'es' if n_crash != 1 else ''}",
        fontweight="bold",
        fontsize=10,
        loc="left",
    )
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    # lateral path with the walls and obstacles at the ship's height
    y = fr["y"]
    wl = np.interp(y, level.left_wall[:, 1], level.left_wall[:, 0])
    wr = np.interp(y, level.right_wall[:, 1], level.right_wall[:, 0])
    ax_x.fill_between(t, level.width * 0 + wl.min() - 40, wl, color="0.6", lw=0)
    ax_x.fill_between(t, wr, wr.max() + 40, color="0.6", lw=0)
    ax_x.plot(t, fr["x"], color="black", lw=1.2, label="ship x")
    ax_x.plot(t, tr["movement_goal_x"], color="purple", lw=0.8, ls="--", label="CCL movement goal")
    for j, ob in enumerate(level.obstacles):
        tob = np.interp(ob.y, y, t) if y[0] <= ob.y <= y[-1] else None
        if tob is not None:
            ax_x.add_patch(
                matplotlib.patches.Ellipse(
                    (tob, ob.x), 2 * ob.r / level.descent_speed, 2 * ob.r, color="dimgray",
                    label="obstacle" if j == 0 else None,
                )
            )  # fmt: skip
            tv = np.interp(ob.y - level.fov, y, t)
            ax_x.annotate("in view", (tv, ob.x), fontsize=6, color="dimgray", ha="center")
            ax_x.plot([tv, tob], [ob.x, ob.x], color="dimgray", lw=0.6, ls=":")
    ax_x.set_ylim(wl.min() - 20, wr.max() + 20)
    ax_x.set_ylabel("lateral x (px)\n← left · right →", fontsize=9)
    ax_x.set_xlabel("time (s)")
    ax_x.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax_x.set_xlim(0, t[-1])
    ax.set_xlim(0, t[-1])


def dynamics_figure(examples: Sequence[Any], noise: str = "on", ccl: str = "compas") -> plt.Figure:
    """LL/HL SoC dynamics of the example runs (paper's example figure), one block each."""
    height = 5.2 * len(examples)
    fig = plt.figure(figsize=(15, height))
    # The first panel's title sits just under the figure's title: fixed inches, not a
    # fraction of the height (0.88 of two blocks left an inch of nothing).
    top = 1.0 - 0.55 / height
    outer = fig.add_gridspec(len(examples), 1, hspace=0.28, top=top, bottom=0.45 / height)
    for i, ex in enumerate(examples):
        gs = outer[i].subgridspec(2, 1, height_ratios=[3, 1.4], hspace=0.08)
        ax = fig.add_subplot(gs[0])
        ax_x = fig.add_subplot(gs[1], sharex=ax)
        plt.setp(ax.get_xticklabels(), visible=False)
        _dynamics_panel(ax, ax_x, ex)
    fig.suptitle(
        f"Example SoC dynamics ({setting_label(setting_key(noise, ccl))})",
        fontsize=12,
        y=1.0 - 0.12 / height,
    )
    return fig
