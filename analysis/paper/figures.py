"""Figures of the paper study (matplotlib, Agg backend; PNG and SVG).

* :func:`results_figure` — laid out like the paper's results figure: the baseline's
  crashes and LL SoC on the left; for every K × CCL-threshold cell, crashes,
  strategy changes, CCL strategy selections, LL and HL SoC before/after strategy
  changes, and mean LL/HL SoC, each averaged over the six levels. Error bars are
  the **95 % confidence interval of the mean over seeds** (t distribution, one
  value per seed = that seed's average over the six levels).
* :func:`dynamics_figure` — LL and HL SoC over time with the CCL threshold, strategy
  changes (the shared input measure), the CCL's strategy selections, crashes and
  the drift zone, above the ship's lateral path with walls and obstacles.

Each noise setting gets its own pair (:func:`figure_names`): ``results.png`` and
``dynamics.png`` for the default noise, ``results-noise-free.png`` and
``dynamics-noise-free.png`` noise-free, so a file name always means one setting;
without the CCL mechanisms of COMPAS (``--ccl paper``) ``-paper-ccl`` is appended.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from soclab.analysis.paper.constants import KS, THRESHOLDS, setting_key, setting_label  # noqa: E402
from soclab.analysis.paper.figure_marks import label_empty_bars, room_for_legend  # noqa: E402
from soclab.common.clock import DT  # noqa: E402

K_COLOURS = {0.3: "#1b9e77", 0.5: "#d95f02", 0.7: "#7570b3"}
LL_COLOUR = "#1f77b4"
HL_COLOUR = "#ff7f0e"
BASELINE_COLOUR = "#7f7f7f"


def _per_seed(runs: pd.DataFrame) -> pd.DataFrame:
    from soclab.analysis.paper.tables import seed_level_average

    return seed_level_average(runs)


def _mean_ci(values: np.ndarray) -> tuple[float, float]:
    from soclab.analysis.paper.tables import ci95

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    ci = ci95(v)
    return float(v.mean()), 0.0 if not np.isfinite(ci) else ci


def _cell_values(per_seed: pd.DataFrame, measure: str) -> dict[tuple[float, float], tuple]:
    out = {}
    full = per_seed[per_seed["variant"] == "full"]
    for (k, t), g in full.groupby(["k", "threshold"]):
        out[(round(k, 3), round(t, 3))] = _mean_ci(g[measure].to_numpy())
    return out


def _grouped_bars(ax: Any, per_seed: pd.DataFrame, measure: str, title: str, ylabel: str) -> None:
    vals = _cell_values(per_seed, measure)
    width = 0.26
    x = np.arange(len(THRESHOLDS))
    for j, k in enumerate(KS):
        means = [vals.get((k, t), (np.nan, np.nan))[0] for t in THRESHOLDS]
        cis = [vals.get((k, t), (np.nan, np.nan))[1] for t in THRESHOLDS]
        ax.bar(
            x + (j - 1) * width,
            means,
            width,
            yerr=cis,
            capsize=3,
            color=K_COLOURS[k],
            label=f"K = {k:g}",
            edgecolor="black",
            linewidth=0.5,
        )
        label_empty_bars(ax, x + (j - 1) * width, means, K_COLOURS[k])
    ax.set_xticks(x, [f"{t:g}" for t in THRESHOLDS])
    ax.set_xlabel("CCL threshold")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    top = np.nanmax([m + c for m, c in vals.values()] + [0.0])
    ax.set_ylim(0, max(1.0, top * 1.2) if measure != "crashes" else max(0.5, top * 1.3))
    ax.grid(axis="y", alpha=0.3)


def _before_after(ax: Any, per_seed: pd.DataFrame, layer: str, title: str) -> None:
    before = _cell_values(per_seed, f"{layer}_soc_before")
    after = _cell_values(per_seed, f"{layer}_soc_after")
    x = np.arange(len(THRESHOLDS))
    width = 0.28
    for j, k in enumerate(KS):
        xs = x + (j - 1) * width
        b = [before.get((k, t), (np.nan, np.nan)) for t in THRESHOLDS]
        a = [after.get((k, t), (np.nan, np.nan)) for t in THRESHOLDS]
        off = 0.06
        ax.errorbar(
            xs - off,
            [v[0] for v in b],
            yerr=[v[1] for v in b],
            fmt="o",
            mfc="white",
            color=K_COLOURS[k],
            capsize=2,
            ms=5,
        )
        ax.errorbar(
            xs + off,
            [v[0] for v in a],
            yerr=[v[1] for v in a],
            fmt="o",
            color=K_COLOURS[k],
            capsize=2,
            ms=5,
        )
        for xi, bv, av in zip(xs, b, a, strict=True):
            ax.annotate(
                "",
                xy=(xi + off, av[0]),
                xytext=(xi - off, bv[0]),
                arrowprops={"arrowstyle": "->", "color": K_COLOURS[k], "lw": 1},
            )
    ax.plot([], [], "o", mfc="white", color="black", label="150 ms before")
    ax.plot([], [], "o", color="black", label="600 ms after")
    ax.set_xticks(x, [f"{t:g}" for t in THRESHOLDS])
    ax.set_xlabel("CCL threshold")
    ax.set_ylabel(f"{layer.upper()} SoC")
    ax.set_yticks(np.linspace(0, 1, 6))
    room_for_legend(ax, 0.0)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper center", ncol=2)
    ax.grid(axis="y", alpha=0.3)


def _mean_soc(ax: Any, per_seed: pd.DataFrame) -> None:
    ll = _cell_values(per_seed, "mean_ll_soc")
    hl = _cell_values(per_seed, "mean_hl_soc")
    x = np.arange(len(THRESHOLDS))
    width = 0.28
    for j, k in enumerate(KS):
        xs = x + (j - 1) * width
        for vals, marker, dx in ((ll, "o", -0.06), (hl, "s", 0.06)):
            v = [vals.get((k, t), (np.nan, np.nan)) for t in THRESHOLDS]
            ax.errorbar(
                xs + dx,
                [m for m, _ in v],
                yerr=[c for _, c in v],
                fmt=marker,
                color=K_COLOURS[k],
                capsize=2,
                ms=5,
            )
    ax.plot([], [], "o", color="black", label="LL SoC")
    ax.plot([], [], "s", color="black", label="HL SoC")
    lo = np.nanmin([m - c for m, c in (*ll.values(), *hl.values())])
    lo = max(0.0, np.floor((lo - 0.06) * 20) / 20)
    ax.set_ylim(lo, 1.0)
    room_for_legend(ax, lo)
    ax.set_xticks(x, [f"{t:g}" for t in THRESHOLDS])
    ax.set_xlabel("CCL threshold")
    ax.set_ylabel("mean SoC over the run")
    ax.set_title("Mean LL and HL SoC (whole run)", fontsize=10)
    ax.legend(fontsize=7, loc="upper center", ncol=2)
    ax.grid(axis="y", alpha=0.3)


def results_figure(runs: pd.DataFrame, noise: str = "on", ccl: str = "compas") -> plt.Figure:
    """The paper's results figure, with 95 % CIs over seeds (see module docstring)."""
    per_seed = _per_seed(runs)
    n_seeds = int(runs["seed_index"].nunique())
    fig = plt.figure(figsize=(15, 7.8))
    gs = fig.add_gridspec(2, 4, width_ratios=[0.55, 1, 1, 1], wspace=0.38, hspace=0.42)
    base = per_seed[per_seed["variant"] == "baseline"]
    for row, (measure, label) in enumerate(
        (("crashes", "crashes per run"), ("mean_ll_soc", "LL SoC"))
    ):
        ax = fig.add_subplot(gs[row, 0])
        m, ci = _mean_ci(base[measure].to_numpy())
        ax.bar([0], [m], 0.5, yerr=[ci], capsize=4, color=BASELINE_COLOUR, edgecolor="black")
        ax.set_xticks([0], ["baseline\n(SCL only,\ndynamic K)"])
        ax.set_xlim(-0.6, 0.6)
        ax.set_ylabel(label)
        ax.set_ylim(0, max(0.5, m * 1.3) if measure == "crashes" else 1.05)
        ax.text(0.3, m, f"{m:.3g}", ha="left", va="center", fontsize=8)
        ax.set_title("Baseline: " + ("crashes" if row == 0 else "mean LL SoC"), fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    _grouped_bars(fig.add_subplot(gs[0, 1]), per_seed, "crashes", "Crashes", "crashes per run")
    _grouped_bars(
        fig.add_subplot(gs[0, 2]),
        per_seed,
        "strategy_changes",
        "Strategy changes (input measure)",
        "changes per run",
    )
    ax = fig.add_subplot(gs[0, 3])
    _grouped_bars(
        ax,
        per_seed,
        "strategy_selections",
        "CCL strategy selections (model-internal)",
        "selections per run",
    )
    _before_after(fig.add_subplot(gs[1, 1]), per_seed, "ll", "LL SoC around strategy changes")
    _before_after(fig.add_subplot(gs[1, 2]), per_seed, "hl", "HL SoC around strategy changes")
    _mean_soc(fig.add_subplot(gs[1, 3]), per_seed)
    fig.suptitle(
        "Simulation results, averaged over the six paper levels "
        f"({n_seeds} seeds per cell; full model: CCL + SCL with fixed K; "
        f"{setting_label(setting_key(noise, ccl))})",
        fontsize=12,
    )
    handles = [
        matplotlib.patches.Patch(facecolor=K_COLOURS[k], edgecolor="black", label=f"K = {k:g}")
        for k in KS
    ]
    fig.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.955),
        ncol=len(KS),
        fontsize=9,
        title="full model, colour = fixed K",
        title_fontsize=9,
        frameon=False,
    )
    fig.subplots_adjust(bottom=0.16, top=0.85)
    fig.text(
        0.5,
        0.015,
        "Bars/points: mean over six levels and all seeds. Error bars: 95 % CI of the mean over "
        "seeds (t; one value per seed = its six-level average); a narrow CI means the result "
        "repeats across seeds (disturbance and model noise drawn from each seed). "
        "SoC before/after: mean over each run's changes, runs without a change left out.",
        ha="center",
        fontsize=8,
        wrap=True,
    )
    return fig


# ------------------------------------------------------------------- dynamics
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


def figure_names(noise: str, ccl: str = "compas") -> dict[str, str]:
    """File stems of a setting's figures: ``results``/``dynamics`` for the default noise,
    with ``-noise-free`` appended for the noise-free model and ``-paper-ccl`` for the
    CCL without COMPAS's mechanisms."""
    suffix = ("" if noise == "on" else "-noise-free") + ("" if ccl == "compas" else f"-{ccl}-ccl")
    return {"results": f"results{suffix}", "dynamics": f"dynamics{suffix}"}


def write_figures(
    runs: pd.DataFrame,
    examples: Sequence[Any],
    out: Path,
    *,
    noise: str = "on",
    ccl: str = "compas",
) -> dict[str, Path]:
    """Write both figures of one (noise, CCL) setting as PNG and SVG into ``out``.

    Returns ``{"results": png, "dynamics": png}`` (the SVG sits beside each PNG).
    """
    out = Path(out)
    paths: dict[str, Path] = {}
    names = figure_names(noise, ccl)
    for key, fig in (
        ("results", results_figure(runs, noise, ccl)),
        ("dynamics", dynamics_figure(examples, noise, ccl)),
    ):
        for ext in ("png", "svg"):
            fig.savefig(
                out / f"{names[key]}.{ext}", dpi=130 if ext == "png" else None, bbox_inches="tight"
            )
        plt.close(fig)
        paths[key] = out / f"{names[key]}.png"
    return paths
