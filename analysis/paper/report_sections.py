"""Markdown pieces of the paper study's ``report.md``: tables, the noise and database
lines, and the data-driven limits of the comparison (:mod:`analysis.paper.report`
assembles them).

Nothing here prints a machine path: the database is named by its backend and file or
database name only, figures by their file names relative to the report.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from soclab.analysis.paper.constants import (
    CCL_LABELS,
    MAIN_MEASURES,
    MEASURES,
    NOISE_LABELS,
    setting_label,
    split_setting,
)
from soclab.analysis.paper.tables import K_EFFECT_MEASURES

LABELS = {
    "crashes": "crashes",
    "strategy_changes": "strategy changes",
    "strategy_selections": "CCL selections",
    "mean_ll_soc": "mean LL SoC",
    "mean_hl_soc": "mean HL SoC",
    "ll_soc_before": "LL before",
    "ll_soc_after": "LL after",
    "hl_soc_before": "HL before",
    "hl_soc_after": "HL after",
    "strategy_changes_50ms": "changes (50 ms)",
    "ll_soc_before_50ms": "LL before (50 ms)",
    "ll_soc_after_50ms": "LL after (50 ms)",
    "hl_soc_before_50ms": "HL before (50 ms)",
    "hl_soc_after_50ms": "HL after (50 ms)",
    "monitor_selections": "monitor selections",
    "ll_soc_before_monitor": "LL before (monitor)",
    "ll_soc_after_monitor": "LL after (monitor)",
    "hl_soc_before_monitor": "HL before (monitor)",
    "hl_soc_after_monitor": "HL after (monitor)",
}
#: Count measures (2 decimals in the tables; SoC gets 3).
COUNTS = ("crashes", "strategy_changes", "strategy_selections", "strategy_changes_50ms",
          "monitor_selections")  # fmt: skip
#: Decimals per measure in the tables (counts get 2, SoC 3).
DECIMALS = {m: (2 if m in COUNTS else 3) for m in MEASURES}


def fmt(mean: float, ci: float, nd: int = 3) -> str:
    """``mean ± ci`` (``–`` for a missing mean, the mean alone for a missing CI)."""
    if mean is None or not np.isfinite(mean):
        return "–"
    if ci is None or not np.isfinite(ci):
        return f"{mean:.{nd}f}"
    return f"{mean:.{nd}f} ± {ci:.{nd}f}"


def level_short(level_id: str) -> str:
    """A level's letter (``a_cone_marked_light`` → ``a``) for narrow table columns."""
    return level_id.split("_")[0]


def condition_markdown(cond: pd.DataFrame, cols: tuple[str, ...] = MAIN_MEASURES) -> str:
    """The level-averaged measures ``cols`` per condition, mean ± 95 % CI over seeds."""
    cols = list(cols)
    lines = [
        "| condition | " + " | ".join(LABELS[c] for c in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for _, r in cond.iterrows():
        cells = [fmt(r[f"{c}_mean"], r[f"{c}_ci95"], DECIMALS[c]) for c in cols]
        lines.append(f"| {r['condition']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def level_markdown(cells: pd.DataFrame, measure: str, nd: int = 2) -> str:
    """One measure's cell means: a row per condition, a column per level."""
    # pivot, not pivot_table(dropna=False): the latter crosses every condition_index
    # with every condition name, giving 10 x 10 rows of which 90 are empty
    piv = cells.pivot(
        index=["condition_index", "condition"], columns="level_id", values=f"{measure}_mean"
    ).sort_index()
    levels = list(piv.columns)
    lines = [
        "| condition | " + " | ".join(level_short(lv) for lv in levels) + " |",
        "|---|" + "---|" * len(levels),
    ]
    for (_, name), row in piv.iterrows():
        lines.append(
            f"| {name} | "
            + " | ".join("–" if not np.isfinite(v) else f"{v:.{nd}f}" for v in row)
            + " |"
        )
    return "\n".join(lines)


def k_effect_markdown(table: pd.DataFrame) -> str:
    """The K-effect table of one noise setting: a row per level × K."""
    lines = [
        "| level | K | " + " | ".join(LABELS[m] for m in K_EFFECT_MEASURES) + " |",
        "|---|---|" + "---|" * len(K_EFFECT_MEASURES),
    ]
    for _, r in table.iterrows():
        cells = [fmt(r[f"{m}_mean"], r[f"{m}_ci95"], DECIMALS[m]) for m in K_EFFECT_MEASURES]
        lines.append(f"| {r['level_id']} | {r['k']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def k_spread_line(table: pd.DataFrame) -> str:
    """Per measure, the level where the K means differ most, and by how much."""
    parts = []
    for m in K_EFFECT_MEASURES:
        spread = table.groupby("level_id")[f"{m}_mean"].agg(lambda v: v.max() - v.min())
        if spread.notna().any():
            lv = spread.idxmax()
            parts.append(f"{LABELS[m]} {spread.max():.{DECIMALS[m]}f} ({level_short(lv)})")
    return "Largest difference between the K means of one level: " + ", ".join(parts) + "."


def _value(v: Any) -> str:
    return f"{v:g}" if isinstance(v, int | float) and not isinstance(v, bool) else repr(v)


def ccl_line(ccl: str) -> str:
    """What a CCL setting sets, read from the model's parameters (the fields
    ``ModelParams.without_compas_ccl()`` changes)."""
    from soclab.model.params import ModelParams

    on = ModelParams.full(k=0.5, threshold=0.5).to_dict()
    off = ModelParams.full(k=0.5, threshold=0.5).without_compas_ccl().to_dict()
    changed = [f for f in on if on[f] != off[f]]
    values = on if ccl == "compas" else off
    text = ", ".join(f"`{f}` = {_value(values[f])}" for f in changed)
    if ccl == "compas":
        return (
            f"- **{CCL_LABELS[ccl]}** (`--ccl compas`, the model's defaults): {text} — the "
            "selection boost, depletion penalty and explanation of low SoC of the authors' "
            "code, which the paper does not describe (model/NOTES.md, items 22–24)."
        )
    return (
        f"- **{CCL_LABELS[ccl]}** (`--ccl paper`, `ModelParams.without_compas_ccl()`): {text} "
        "— only what the paper describes."
    )


def noise_line(setting: str) -> str:
    """What a noise setting sets, read from the model's parameters themselves: the
    fields ``ModelParams.without_noise()`` changes, and the retrieval noise if that
    switch leaves it on (so the report cannot claim more than the switch does)."""
    from soclab.model.params import ModelParams

    on = ModelParams.full(k=0.5, threshold=0.5).to_dict()
    off = ModelParams.full(k=0.5, threshold=0.5).without_noise().to_dict()
    changed = [f for f in on if on[f] != off[f]]
    values = on if setting == "on" else off
    text = ", ".join(f"`{f}` = {_value(values[f])}" for f in changed)
    kept = [f for f in ("retrieval_noise",) if f in on and f not in changed and on[f]]
    if setting == "off":
        head = f"- **{NOISE_LABELS['off']}** (`--noise off`, `ModelParams.without_noise()`): "
        tail = "".join(
            f"; `{f}` stays {_value(off[f])} (not part of `ModelParams.without_noise()`)"
            for f in kept
        )
    else:
        head = f"- **{NOISE_LABELS['on']}** (`--noise on`, the model's defaults): "
        tail = "".join(f", `{f}` = {_value(on[f])}" for f in kept)
        tail += ' (model/NOTES.md, "Sensorimotor noise")'
    return head + text + tail + "."


def database_text(where: str) -> str:
    """The database as the report may name it: backend and file or database name only."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        url = make_url(where)
    except (ArgumentError, ValueError):
        return "the database given by `--db`"
    name = url.database or ""
    if url.get_backend_name() == "sqlite":
        if name in ("", ":memory:"):
            return "an in-memory SQLite database"
        return f"SQLite file `{name.replace(chr(92), '/').rsplit('/', 1)[-1]}`"
    return f"{url.get_backend_name()} database `{name}`" if name else url.get_backend_name()


def _same_levels(cells: pd.DataFrame, a: str, b: str) -> float | None:
    """Largest absolute difference between the cell means of two levels (None if absent)."""
    cols = [f"{m}_mean" for m in MEASURES]
    x = cells[cells["level_id"] == a].set_index("condition")[cols]
    y = cells[cells["level_id"] == b].set_index("condition")[cols]
    if x.empty or y.empty:
        return None
    d = (x - y.reindex(x.index)).abs().to_numpy()
    return float(np.nanmax(d)) if np.isfinite(d).any() else 0.0


def setting_limits(setting: str, res: dict[str, Any], n_seeds: int) -> list[str]:
    """The data-driven limits of one (noise, CCL) setting, as markdown bullets."""
    from soclab.analysis.paper.stats import MIN_CRASH_RATE

    runs, cells = res["runs"], res["cells"]
    tag = f"({setting_label(setting)})"
    full = runs[runs["variant"] == "full"]
    base = runs[runs["variant"] == "baseline"]
    out = []
    crash_levels = sorted(full.loc[full["crashes"] > 0, "level_id"].unique())
    crash_rate = (full["crashes"] > 0).mean()
    line = (
        f"- **Crashes {tag}.** Full model: {full['crashes'].mean():.3f} crashes per run, "
        f"{100 * crash_rate:.1f} % of runs with any crash, on "
        f"{', '.join(crash_levels) or 'no level'}; baseline {base['crashes'].mean():.3f} per run."
    )
    if crash_rate < MIN_CRASH_RATE:
        line += " Too few crashes to test the crash claims; they are reported as not testable."
    out.append(line)
    distinct = cells["n_distinct_runs"]
    out.append(
        f"- **Variation across seeds {tag}.** Distinct outcomes (crashes, changes, mean LL SoC, "
        f"CCL strategies) among the {n_seeds} seeds of a cell: median {distinct.median():.0f}, "
        f"minimum {distinct.min():.0f}. Where seeds repeat the same run, the CIs over seeds "
        "show reproducibility, not generality."
    )
    by_k = full.groupby("k")[["strategy_changes", "crashes", "mean_ll_soc"]].mean()
    spread = (by_k.max() - by_k.min()).to_dict()
    out.append(
        f"- **What K changes {tag}.** Averaged over levels and thresholds, the means by K "
        f"differ by at most {spread['strategy_changes']:.2f} strategy changes, "
        f"{spread['crashes']:.3f} crashes and {spread['mean_ll_soc']:.3f} LL SoC per run; "
        "per level see *Effect of K per level*."
    )
    same_de = _same_levels(cells, "d_unmarked_medium_long", "e_unmarked_medium_short")
    if same_de is not None and same_de < 0.005:
        out.append(
            f"- **d and e give the same numbers {tag}** (largest difference of any cell mean: "
            f"{same_de:.4f}). The two levels differ in the time from the drift onset to the "
            "obstacle coming into view (docs/design.md §2), which therefore leaves the "
            "model's measures unchanged."
        )
    for e in res["examples"]:
        if e.panel == "b" and int(e.result.crashes[0]) == 0:
            out.append(
                f"- **Example (b) does not crash {tag}.** The paper's example (b) fails to avoid "
                "the obstacle after the hidden disturbance; this run passes it "
                f"({e.level_id}, {e.condition})."
            )
    return out


def setting_comparisons(results: dict[str, dict[str, Any]]) -> list[str]:
    """Bullets comparing the full-model means of settings that differ in one thing: the
    noise (within a CCL setting) and the CCL (within a noise setting)."""
    means = {
        s: r["runs"].loc[r["runs"]["variant"] == "full", list(K_EFFECT_MEASURES)].mean()
        for s, r in results.items()
    }
    parts = {s: split_setting(s) for s in results}
    out = []
    for a, (na, ca) in parts.items():
        for b, (nb, cb) in parts.items():
            if (ca == cb and (na, nb) == ("off", "on")) or (
                na == nb and (ca, cb) == ("compas", "paper")
            ):
                what = (
                    f"the noise ({CCL_LABELS[ca]})"
                    if ca == cb
                    else f"COMPAS's CCL mechanisms ({NOISE_LABELS[na]})"
                )
                step = "noise-free → default noise" if ca == cb else "COMPAS CCL → paper's CCL"
                nums = ", ".join(
                    f"{LABELS[m]} {means[a][m]:.{DECIMALS[m]}f} → {means[b][m]:.{DECIMALS[m]}f}"
                    for m in K_EFFECT_MEASURES
                )
                verb = "changes" if ca == cb else "change"
                out.append(f"- **What {what} {verb}.** Full model, per run, {step}: {nums}.")
    return out
