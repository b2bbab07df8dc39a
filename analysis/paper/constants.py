"""The paper study's fixed design (Kahl et al. 2021, §4): seeds, the K and threshold grid,
the noise and CCL settings, the example runs and the per-run measure columns.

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
#: CCL settings: "compas" = the defaults (the selection boost, depletion penalty and
#: disturbance explanation of the authors' code on), "paper" =
#: ``ModelParams.without_compas_ccl()`` (only what the paper describes).
CCL_SETTINGS = ("compas", "paper")
#: What ``--ccl`` accepts: one setting (the default "compas"), or both.
CCL_CHOICES = {"compas": ("compas",), "paper": ("paper",), "both": CCL_SETTINGS}
#: How a CCL setting is named in tables and the report.
CCL_LABELS = {"compas": "COMPAS CCL", "paper": "paper's CCL"}


def setting_key(noise: str, ccl: str = "compas") -> str:
    """The key of one (noise, CCL) setting of the study: the noise setting alone for the
    default CCL ("off", "on"), with ``-paper-ccl`` appended for the paper's CCL."""
    return noise if ccl == "compas" else f"{noise}-{ccl}-ccl"


def split_setting(key: str) -> tuple[str, str]:
    """``(noise, ccl)`` of a :func:`setting_key`."""
    noise, _, rest = key.partition("-")
    return noise, (rest.removesuffix("-ccl") or "compas")


def setting_label(key: str, with_ccl: bool = True) -> str:
    """A setting's name in the report ("noise-free", "default noise, paper's CCL");
    with ``with_ccl`` the COMPAS CCL is named as well."""
    noise, ccl = split_setting(key)
    if ccl == "compas" and not with_ccl:
        return NOISE_LABELS[noise]
    return f"{NOISE_LABELS[noise]}, {CCL_LABELS[ccl]}"


#: The examples of the dynamics figure: (panel, level id, K, threshold, seed index).
EXAMPLES = (
    ("a", "a_cone_marked_light", 0.5, 0.7, 0),
    ("b", "e_unmarked_medium_short", 0.5, 0.7, 0),
)

#: Strategy changes at 50 ms steps (one ACT-R cycle, ``analysis.measures.ACTR_STEP_S``)
#: and the SoC around them, and the model's own monitor-triggered selections and the
#: SoC around them: per-run columns beside the ones of :data:`MAIN_MEASURES`, which
#: count at the measure's default 10 ms steps (``analysis.measures.STEP_S``).
EXTRA_MEASURES = (
    "strategy_changes_50ms",
    "ll_soc_before_50ms",
    "ll_soc_after_50ms",
    "hl_soc_before_50ms",
    "hl_soc_after_50ms",
    "monitor_selections",
    "ll_soc_before_monitor",
    "ll_soc_after_monitor",
    "hl_soc_before_monitor",
    "hl_soc_after_monitor",
)
#: Per-run measure columns of the main tables, in report order.
MAIN_MEASURES = (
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
#: Every per-run measure column.
MEASURES = (*MAIN_MEASURES, *EXTRA_MEASURES)
#: How the measures around a strategy change are read on each basis the claims are
#: ruled on: the 10 ms steps (the measure's default, the column names themselves),
#: the 50 ms steps, and the model's monitor-triggered selections in place of the
#: changes in the input (model-internal; a person has none).
CHANGE_BASES = {
    "10ms": {},
    "50ms": {m: f"{m}_50ms" for m in (
        "strategy_changes", "ll_soc_before", "ll_soc_after", "hl_soc_before", "hl_soc_after"
    )},
    "monitor": {"strategy_changes": "monitor_selections", **{m: f"{m}_monitor" for m in (
        "ll_soc_before", "ll_soc_after", "hl_soc_before", "hl_soc_after"
    )}},
}  # fmt: skip
#: How a basis is named in the report.
BASIS_LABELS = {
    "10ms": "10 ms steps",
    "50ms": "50 ms steps",
    "monitor": "monitor-triggered selections",
}
#: The claims that use strategy changes, ruled on again on each other basis.
BASIS_CLAIMS = {"50ms": (2, 3, 4, 6, 7), "monitor": (2, 6, 7)}
#: The basis the main verdicts are read on (the measure's default step).
MAIN_BASIS = "10ms"
