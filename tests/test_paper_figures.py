"""The results figure shows every value: no point under a legend, no bar of height 0 unlabelled."""

from __future__ import annotations

import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from soclab.analysis.paper.constants import KS, MEASURES, THRESHOLDS  # noqa: E402
from soclab.analysis.paper.figures import results_figure  # noqa: E402


def runs_like_the_noise_free_model() -> pd.DataFrame:
    """Baseline and the 9 cells, 3 seeds: K = 0.7 never crashes and keeps SoC near 1
    (as the noise-free model does), so its bars are 0 and its points at the top."""
    rows = []
    cells = [("baseline", "baseline", np.nan, np.nan)] + [
        (f"k{k}_t{t}", "full", k, t) for k, t in itertools.product(KS, THRESHOLDS)
    ]
    for ci, (cond, variant, k, t) in enumerate(cells):
        for seed in range(3):
            high = k == 0.7
            rows.append(
                {
                    "condition_index": ci, "condition": cond, "variant": variant, "k": k,
                    "threshold": t, "seed_index": seed, "level_id": "a",
                    "crashes": 0.0 if (high or variant == "baseline") else 0.33,
                    "strategy_changes": 1.0 + 0.1 * seed,
                    "strategy_selections": 4.0 + seed,
                    "mean_ll_soc": 0.985 + 0.002 * seed if high else 0.84,
                    "mean_hl_soc": 0.99 if high else 0.85,
                    "ll_soc_before": 0.99 if high else 0.4, "ll_soc_after": 0.6,
                    "hl_soc_before": 0.99 if high else 0.5, "hl_soc_after": 0.75,
                }
            )  # fmt: skip
    runs = pd.DataFrame(rows)
    for measure in MEASURES:  # measures these panels do not draw
        if measure not in runs:
            runs[measure] = np.nan
    return runs


def test_no_point_lies_under_a_legend_and_zero_bars_say_0():
    fig = results_figure(runs_like_the_noise_free_model(), "off")
    fig.canvas.draw()
    checked = 0
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        box = legend.get_window_extent().padded(2)
        for line in ax.lines:
            xy = np.column_stack(line.get_data()).astype(float)
            xy = xy[np.isfinite(xy).all(axis=1)]
            if not len(xy):
                continue
            for px, py in ax.transData.transform(xy):
                assert not box.contains(px, py), (ax.get_title(), px, py)
            checked += len(xy)
    assert checked > 50  # the SoC panels' points were all looked at
    crashes = next(ax for ax in fig.axes if ax.get_title() == "Crashes")
    zeros = [t for t in crashes.texts if t.get_text() == "0"]
    assert len(zeros) == len(THRESHOLDS)  # one per K = 0.7 bar
    heights = {round(p.get_x() + p.get_width() / 2, 3): p.get_height() for p in crashes.patches}
    for t in zeros:
        assert heights[round(t.xy[0], 3)] == 0
    plt.close(fig)
