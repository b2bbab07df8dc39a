"""The paper study's fixed design (Kahl et al. 2021, §4): seeds, the K and threshold grid,
the noise settings, the example runs and the per-run measure columns.

A leaf: every module of the study reads these, and this module reads none of them.
"""

from __future__ import annotations

DEFAULT_SEEDS = 20
KS = (0.3, 0.5, 0.7)
THRESHOLDS = (0.3, 0.5, 0.7)
#: Noise settings of the study: "off" = ``ModelParams.without_noise()``, "on" = defaults.
NOISE_SETTINGS = ("off", "on")
#: What ``--noise`` accepts: one setting, or both (the default) in the order of the report.
NOISE_CHOICES = {"both": NOISE_SETTINGS, "off": ("off",), "on": ("on",)}
#: How a noise setting is named in tables and the report.
NOISE_LABELS = {"off": "noise-free", "on": "default noise"}
#: The examples of the dynamics figure: (panel, level id, K, threshold, seed index).
EXAMPLES = (
    ("a", "a_cone_marked_light", 0.5, 0.7, 0),
    ("b", "e_unmarked_medium_short", 0.5, 0.7, 0),
)

#: Per-run measure columns, in report order.
MEASURES = (
    "crashes",
    "strategy_changes",
    "strategy_selections",
    "mean_ll_soc",
    "mean_hl_soc",
    "ll_soc_before",
    "ll_soc_after",
    "hl_soc_before",
    "hl_soc_after",
)
