"""``report.md`` and ``cells.csv`` of the paper study (figures embedded, every claim judged).

The report states, for each qualitative claim of Kahl et al. (2021) §4.2, whether
our runs show it (**holds** / **does not hold** / **not testable**), with the numbers
and the test (see :mod:`analysis.paper_stats` for the units and the rule). It never
hides a failed claim, and it lists what limits the comparison with the paper.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from soclab.analysis.paper import MEASURES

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
}


def _fmt(mean: float, ci: float, nd: int = 3) -> str:
    if mean is None or not np.isfinite(mean):
        return "–"
    if ci is None or not np.isfinite(ci):
        return f"{mean:.{nd}f}"
    return f"{mean:.{nd}f} ± {ci:.{nd}f}"


def _condition_markdown(cond: pd.DataFrame) -> str:
    cols = list(MEASURES)
    head = "| condition | " + " | ".join(LABELS[c] for c in cols) + " |"
    sep = "|---|" + "---|" * len(cols)
    lines = [head, sep]
    for _, r in cond.iterrows():
        nd = {
            c: (2 if c in ("crashes", "strategy_changes", "strategy_selections") else 3)
            for c in cols
        }
        cells = [_fmt(r[f"{c}_mean"], r[f"{c}_ci95"], nd[c]) for c in cols]
        lines.append(f"| {r['condition']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _level_markdown(cells: pd.DataFrame, measure: str, nd: int = 2) -> str:
    # pivot, not pivot_table(dropna=False): the latter crosses every condition_index
    # with every condition name, giving 10 x 10 rows of which 90 are empty
    piv = cells.pivot(
        index=["condition_index", "condition"], columns="level_id", values=f"{measure}_mean"
    ).sort_index()
    levels = list(piv.columns)
    lines = [
        "| condition | " + " | ".join(lv.split("_")[0] for lv in levels) + " |",
        "|---|" + "---|" * len(levels),
    ]
    for (_, name), row in piv.iterrows():
        lines.append(
            f"| {name} | "
            + " | ".join("–" if not np.isfinite(v) else f"{v:.{nd}f}" for v in row)
            + " |"
        )
    return "\n".join(lines)


def _same_levels(cells: pd.DataFrame, a: str, b: str) -> float | None:
    """Largest absolute difference between the cell means of two levels (None if absent)."""
    cols = [f"{m}_mean" for m in MEASURES]
    x = cells[cells["level_id"] == a].set_index("condition")[cols]
    y = cells[cells["level_id"] == b].set_index("condition")[cols]
    if x.empty or y.empty:
        return None
    d = (x - y.reindex(x.index)).abs().to_numpy()
    return float(np.nanmax(d)) if np.isfinite(d).any() else 0.0


def _verdict_md(v: str) -> str:
    return f"**{v}**"


def _noise_line(noise: bool) -> str:
    """How the model's sensorimotor noise was set for this study."""
    from soclab.model.params import ModelParams

    p = ModelParams.full(k=0.5, threshold=0.5)
    if not noise:
        return "**Model noise:** off (`--no-noise`): no perceptual noise, no motor delay or jitter."
    return (
        f"**Model noise:** perceptual σ = {p.perception_noise:g} px on the ship position the SCL sees, "
        f"motor delay {p.motor_delay_ticks} ticks ({1000 * p.motor_delay_ticks / 60:.0f} ms), "
        f'key-change jitter probability {p.motor_jitter:g} (model/NOTES.md, "Sensorimotor noise"; '
        "defaults chosen from the literature before any result was seen, not tuned)."
    )


def write_report(
    out: Path,
    runs: pd.DataFrame,
    cells: pd.DataFrame,
    claims: list[dict[str, Any]],
    figures: dict[str, Path],
    examples: list[Any],
    meta: dict[str, Any],
) -> dict[str, Path]:
    """Write ``cells.csv``, ``runs.csv`` and ``report.md`` into ``out``; returns their paths."""
    from soclab.analysis.paper_stats import ALPHA, MIN_CRASH_RATE, condition_table
    from soclab.data.provenance import git_commit, software_version

    out = Path(out)
    cells_path = out / "cells.csv"
    cells.to_csv(cells_path, index=False)
    runs_path = out / "runs.csv"
    runs.to_csv(runs_path, index=False)
    cond = condition_table(runs)
    n_seeds = meta["n_seeds"]
    full = runs[runs["variant"] == "full"]
    base = runs[runs["variant"] == "baseline"]
    distinct = cells.groupby("level_id")["n_distinct_runs"].max().to_dict()
    db = meta.get("database") or {}
    timings = meta["timings"]
    lines: list[str] = []
    w = lines.append
    w("# Paper study: Kahl, Wiese, Russwinkel & Kopp (2021), §4 — reproduction with soclab")
    w("")
    w(
        f"Generated {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')} by "
        f"`soclab paper --seeds {n_seeds} --seed {meta['master_seed']} --workers {meta['workers']}"
        f"{'' if meta.get('noise', True) else ' --no-noise'}` "
        f"(soclab {software_version()}, commit {git_commit() or 'unknown'})."
    )
    w("")
    w(
        f"**Grid:** 10 conditions (baseline: SCL only, dynamic K; full model: fixed K ∈ {{0.3, 0.5, 0.7}} "
        f"× CCL threshold ∈ {{0.3, 0.5, 0.7}}) × 6 paper levels × {n_seeds} seeds = "
        f"{meta['n_runs']} runs. Run seeds: `SeedSequence({meta['master_seed']}, spawn_key=(level, seed))`; "
        "all conditions meet the same seeds on a level (common random numbers)."
    )
    w("")
    w(_noise_line(meta.get("noise", True)))
    w("")
    w(
        f"**Wall time:** {timings.get('total_s', float('nan')):.1f} s in all "
        f"(grid {timings.get('grid_s', 0):.1f} s on {meta['workers']} worker(s), examples "
        f"{timings.get('examples_s', 0):.1f} s, database {timings.get('record_s', 0):.1f} s, "
        f"statistics {timings.get('stats_s', 0):.1f} s, figures {timings.get('figures_s', 0):.1f} s)."
    )
    if db:
        w("")
        w(
            f"**Database:** {db.get('db')}; one summaries-only model session per condition "
            f"(session ids {min(db['sessions'].values())}–{max(db['sessions'].values())}), "
            "example runs with frames and model frames: "
            + ", ".join(f"({k}) run {v}" for k, v in db.get("example_run_ids", {}).items())
            + "."
        )
    w("")
    w("## Claims of §4.2")
    w("")
    w("| # | claim (paper §4.2) | verdict | numbers |")
    w("|---|---|---|---|")
    for c in claims:
        w(f"| {c['id']} | {c['claim']} | {_verdict_md(c['verdict'])} | {c['summary']} |")
    w("")
    w(
        "**Tests.** Two-sided Wilcoxon signed-rank tests, paired. *Cells* (primary, decides the "
        "verdict): units are the grid cells the claim pools over (condition × level for claims 1–2, "
        "K × level for the threshold claims, threshold × level for the K claims), each averaged over "
        "its seeds. *Runs* (seeds × levels, reported too): units are single runs paired by level and "
        f"seed. A directional claim holds when the cell-level difference has the claimed sign and "
        f"p < {ALPHA}. Crash claims are *not testable* when fewer than {100 * MIN_CRASH_RATE:.0f} % "
        "of the compared runs crash at all. Why cells decide: the seeds of one cell share level and "
        "parameters, and where the model's noise is small they can repeat the same run, which a "
        "run-level test would count as independent evidence (distinct runs among the seeds of a "
        "cell, at most: "
        + ", ".join(f"{k.split('_')[0]} {v}" for k, v in sorted(distinct.items()))
        + "); a run-level test would count the copies as independent evidence."
    )
    w("")
    for c in claims:
        w(f"### Claim {c['id']}: {c['claim']}")
        w("")
        w(f"Verdict: {_verdict_md(c['verdict'])}. {c['summary']}.")
        w("")
        for line in c["test_lines"]:
            w(f"- {line}")
        if c["extra"].get("parts"):
            w("- parts: " + "; ".join(f"{k} — **{v}**" for k, v in c["extra"]["parts"].items()))
        if c["extra"].get("crash_note"):
            w(f"- crashes: {c['extra']['crash_note']}")
        w("")
    w("## Figures")
    w("")
    w(f"![Results: crashes, strategy changes and SoC by condition]({figures['results'].name})")
    w("")
    w(
        "*Results figure (after the paper's): left, the baseline's crashes and LL SoC; right, the full "
        "model by CCL threshold (x) and K (colour). Means over the six levels and all seeds; error "
        "bars: 95 % CI of the mean over seeds (t distribution, one value per seed = its six-level "
        "average). Strategy changes are the shared input measure; CCL selections are the model's "
        "internal strategy choices (a person has none).* SVG: `results.svg`."
    )
    w("")
    w(f"![Example SoC dynamics]({figures['dynamics'].name})")
    w("")
    ex_text = "; ".join(
        f"({e.panel}) {e.level_id}, {e.condition}, seed {e.seed}: "
        f"{int(e.result.crashes[0])} crash(es), {e.change_times.size} strategy change(s), "
        f"{len(e.result.selections[0])} CCL selection(s) "
        f"({' '.join(s['strategy'] for s in e.result.selections[0]) or '–'})"
        for e in examples
    )
    w(
        "*Example dynamics (after the paper's figure): LL SoC (blue), HL SoC (orange, 0.1 steps), the "
        "CCL threshold (dashed), strategy changes found by the input measure (green dotted), the CCL's "
        "strategy selections (purple triangles, named), crashes (red X), and the drift zone (shaded); "
        f"below, the ship's lateral path with walls and obstacles.* {ex_text}. SVG: `dynamics.svg`."
    )
    w("")
    w("## Level-averaged results per condition")
    w("")
    w(
        f"Mean over six levels ± 95 % CI over {n_seeds} seeds (t). SoC before/after: runs with ≥ 1 change."
    )
    w("")
    w(_condition_markdown(cond))
    w("")
    w("## Per level")
    w("")
    for measure, nd in (
        ("strategy_changes", 2),
        ("strategy_selections", 2),
        ("crashes", 2),
        ("mean_ll_soc", 3),
        ("ll_soc_before", 3),
        ("ll_soc_after", 3),
    ):
        w(
            f"**{LABELS[measure]}** (mean over seeds; – = no run of the cell has a strategy change)"
            if "before" in measure or "after" in measure
            else f"**{LABELS[measure]}** (mean over seeds)"
        )
        w("")
        w(_level_markdown(cells, measure, nd))
        w("")
    w(
        "Every cell with mean, SD, 95 % CI half-width and n for every measure: `cells.csv`; every run: `runs.csv`."
    )
    w("")
    w("## Limits of this comparison")
    w("")
    crash_levels = sorted(full.loc[full["crashes"] > 0, "level_id"].unique())
    crash_rate = (full["crashes"] > 0).mean()
    line = (
        f"- **Crashes.** Full model: {full['crashes'].mean():.3f} crashes per run, "
        f"{100 * crash_rate:.1f} % of runs with any crash, on {', '.join(crash_levels) or 'no level'}; "
        f"baseline {base['crashes'].mean():.3f} per run."
    )
    if crash_rate < MIN_CRASH_RATE:
        line += " Too few crashes to test the crash claims; they are reported as not testable."
    w(line)
    distinct = runs.groupby(["condition", "level_id"]).apply(
        lambda g: g[["crashes", "strategy_changes", "mean_ll_soc"]].drop_duplicates().shape[0],
        include_groups=False,
    )
    w(
        f"- **Variation across seeds.** Distinct outcomes (crashes, changes, mean LL SoC) among the "
        f"{n_seeds} seeds of a cell: median {distinct.median():.0f}, minimum {distinct.min():.0f}. "
        "Where seeds repeat the same run, the CIs over seeds show reproducibility, not generality."
    )
    by_k = full.groupby("k")[["strategy_changes", "crashes", "mean_ll_soc"]].mean()
    spread = (by_k.max() - by_k.min()).to_dict()
    w(
        "- **What K changes.** Means by K differ by at most "
        f"{spread['strategy_changes']:.2f} strategy changes, {spread['crashes']:.3f} crashes and "
        f"{spread['mean_ll_soc']:.3f} LL SoC per run: K shapes each run but barely moves the averages, "
        "which is why the K claims (4, 5, 7) are hard to show and K is hard to fit (`soclab recover`)."
    )
    w(
        "- **Strategy changes (input measure) vs CCL selections.** The measure (SPEC §5) counts the "
        "onsets of held (≥ 6 × 50 ms) steering runs whose direction differs from the previous held "
        "run; the first held run counts. Drift compensation by pulsed key presses that is at least "
        "2 ticks in 3 counts as a direction. A CCL selection that keeps the ship on its path "
        "(e.g. `stay`) leaves no trace in the input, so the two counts differ; the paper's claims "
        "about strategy changes are judged on the measure, which is what a human study can observe."
    )
    same_de = _same_levels(cells, "d_unmarked_medium_long", "e_unmarked_medium_short")
    if same_de is not None and same_de < 0.005:
        w(
            "- **d and e give the same numbers** (largest difference of any cell mean: "
            f"{same_de:.4f}). Both levels have the same hidden medium drift; the model's SoC "
            "reacts to the drift onset (the same in both) and not to the obstacle, which it passes "
            "without losing control, so the time until the obstacle (the point of d vs e) has no "
            "effect on the model."
        )
    for e in examples:
        if e.panel == "b" and int(e.result.crashes[0]) == 0:
            w(
                "- **Example (b) does not crash.** The paper's example (b) fails to avoid the "
                "obstacle after the hidden disturbance; our model compensates the drift and "
                "passes the obstacle (" + e.level_id + ")."
            )
    mean_ll = float(full["mean_ll_soc"].mean())
    w(
        "- **Why HL SoC sits above LL SoC (claim 1).** Eq. 7 raises HL by 0.1 whenever LL > HL "
        "but lowers it only when LL < HL − 0.1, so HL stays up to 0.1 above a slowly changing LL; "
        "HL ≥ LL follows largely from the update rule itself."
    )
    if mean_ll < 0.7:
        w(
            f"- **LL SoC is low on average ({mean_ll:.2f}).** The eq. 6 kernel is 1 bin wide (as in "
            "COMPAS), narrower than the perceptual noise on the perceived movement, so even a correct "
            "prediction scores well below 1 and LL SoC mostly tracks noise. A kernel that includes the "
            "agent's own sensory noise would raise it; that is an open modelling decision "
            "(model/NOTES.md). `soclab paper --no-noise` shows the noise-free model for comparison."
        )
    w("")
    report_path = out / "report.md"
    report_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return {"report": report_path, "cells": cells_path, "runs": runs_path, **figures}
