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
from soclab.analysis.paper.dynamics import dynamics_figure  # noqa: E402
from soclab.analysis.paper.figure_marks import label_empty_bars, room_for_legend  # noqa: E402

K_COLOURS = {0.3: "#1b9e77", 0.5: "#d95f02", 0.7: "#7570b3"}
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
def figure_names(noise: str, ccl: str = "compas") -> dict[str, str]:
    """File stems of a setting's figures: ``results``/``dynamics`` for the default noise,
    with ``-noise-free`` appended for the noise-free model and ``-paper-ccl`` for the
    CCL without COMPAS's mechanisms."""
    suffix = ("" if noise == "on" else "-noise-free") + ("" if ccl == "compas" else f"-{ccl}-ccl")
    return {"results": f"results{suffix}", "dynamics": f"dynamics{suffix}"}


#: the margin around a figure's drawn parts (matplotlib's savefig.pad_inches default)
TIGHT_PAD_INCHES = 0.1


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
        # the tight box once for both files: "tight" would draw each file twice to find it
        fig.draw_without_rendering()
        box = fig.get_tightbbox().padded(TIGHT_PAD_INCHES)
        for ext in ("png", "svg"):
            fig.savefig(
                out / f"{names[key]}.{ext}", dpi=130 if ext == "png" else None, bbox_inches=box
            )
        plt.close(fig)
        paths[key] = out / f"{names[key]}.png"
    return paths
