"""``report.md``, ``cells.csv``, ``k_effect.csv`` and ``runs.csv`` of the paper study.

The report states, for each qualitative claim of Kahl et al. (2021) §4.2, whether
our runs show it (**holds** / **does not hold** / **not testable**), with the numbers
and the test (see :mod:`analysis.paper.stats` for the units and the rule), once per
setting and side by side: per CCL setting (with COMPAS's mechanisms, then without),
noise-free first, then with the default noise. Strategy changes are counted at the
measure's default 10 ms steps; the claims that use them are ruled on again at 50 ms
steps and around the model's monitor-triggered selections (:mod:`analysis.paper.bases`).
It never hides a failed claim, and it lists what limits the comparison with the paper.
It names no machine path (figures by file name, the database by backend and file
name) and cites the paper and ``docs/design.md``.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import pandas as pd
from soclab.analysis.paper import report_sections as sec
from soclab.analysis.paper.bases import claim_label
from soclab.analysis.paper.constants import (
    CCL_CHOICES,
    EXTRA_MEASURES,
    setting_label,
    split_setting,
)
from soclab.analysis.paper.report_sections import LABELS

#: The per-level tables of the report: measure and decimals.
PER_LEVEL = (
    ("strategy_changes", 2),
    ("strategy_selections", 2),
    ("crashes", 2),
    ("mean_ll_soc", 3),
    ("ll_soc_before", 3),
    ("ll_soc_after", 3),
)


def _title(setting: str, with_ccl: bool = False) -> str:
    """A setting's name at the start of a heading or line ("Noise-free")."""
    label = setting_label(setting, with_ccl)
    return label[0].upper() + label[1:]


def _verdict_md(v: str) -> str:
    return f"**{v}**"


def _csv(out: Path, name: str, results: dict[str, dict[str, Any]], key: str) -> Path:
    """One table of every setting, stacked, with the ``noise`` and ``ccl`` columns first."""
    parts = []
    for s, r in results.items():
        t = r[key].copy()
        for column, value in zip(("noise", "ccl"), split_setting(s), strict=True):
            if column not in t.columns:
                t[column] = value
        head = ["noise", "ccl"]
        parts.append(t[[*head, *[c for c in t.columns if c not in head]]])
    path = out / name
    pd.concat(parts, ignore_index=True).to_csv(path, index=False)
    return path


def _command(meta: dict[str, Any]) -> str:
    settings = meta["noise"]
    flag = "" if len(settings) > 1 else f" --noise {settings[0]}"
    ccls = tuple(meta.get("ccl", ("compas",)))
    if ccls != CCL_CHOICES["compas"]:
        flag += " --ccl " + next(k for k, v in CCL_CHOICES.items() if v == ccls)
    return (
        f"soclab paper --seeds {meta['n_seeds']} --seed {meta['master_seed']} "
        f"--workers {meta['workers']}{flag}"
    )


def write_report(
    out: Path,
    runs: pd.DataFrame,
    results: dict[str, dict[str, Any]],
    meta: dict[str, Any],
) -> dict[str, Path]:
    """Write ``cells.csv``, ``k_effect.csv``, ``runs.csv`` and ``report.md`` into ``out``.

    ``results`` maps each setting (``constants.setting_key``: "off", "on", "off-paper-ccl",
    "on-paper-ccl"; in report order) to its ``runs``, ``cells``, ``k_effect``,
    ``claims``, ``examples`` and ``figures``. Returns the paths written, figures
    included (keys as ``figures.figure_names`` gives them).
    """
    from soclab.analysis.paper.figures import figure_names
    from soclab.analysis.paper.stats import ALPHA, MIN_CRASH_RATE
    from soclab.analysis.paper.tables import condition_table
    from soclab.data.provenance import git_commit, software_version

    out = Path(out)
    paths = {
        "cells": _csv(out, "cells.csv", results, "cells"),
        "k_effect": _csv(out, "k_effect.csv", results, "k_effect"),
    }
    paths["runs"] = out / "runs.csv"
    runs.to_csv(paths["runs"], index=False)
    for s, r in results.items():
        names = figure_names(*split_setting(s))
        paths.update({names[k]: v for k, v in r["figures"].items()})
    settings = list(results)
    with_ccl = len({split_setting(s)[1] for s in settings}) > 1
    labels = [setting_label(s, with_ccl) for s in settings]
    titles = [_title(s, with_ccl) for s in settings]
    n_seeds = meta["n_seeds"]
    db = meta.get("database") or {}
    timings = meta["timings"]
    lines: list[str] = []
    w = lines.append
    w("# Paper study: Kahl, Wiese, Russwinkel & Kopp (2021), §4 — reproduction with soclab")
    w("")
    w(
        f"Generated {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')} by "
        f"`{_command(meta)}` (soclab {software_version()}, commit {git_commit() or 'unknown'})."
    )
    w("")
    n_per = meta["n_runs"] // len(settings)
    w(
        "**Grid:** 10 conditions (baseline: SCL only, dynamic K; full model: fixed K ∈ "
        "{0.3, 0.5, 0.7} × CCL threshold ∈ {0.3, 0.5, 0.7}; docs/design.md §4.4) × "
        f"{runs['level_id'].nunique()} paper levels × {n_seeds} seeds = {n_per} runs per "
        "setting, "
        f"{len(settings)} setting{'s' if len(settings) > 1 else ''} ({', '.join(labels)}), "
        f"{meta['n_runs']} runs in all. "
        f"Run seeds: `SeedSequence({meta['master_seed']}, spawn_key=(level, seed))`; all "
        "conditions (and every setting) meet the same seeds on a level (common random "
        "numbers)."
    )
    w("")
    w("**Noise settings** (`--noise both`, the default, runs both; `--noise off` or `on` one):")
    w("")
    for n in meta["noise"]:
        w(sec.noise_line(n))
    w("")
    w(
        "**CCL settings** (`--ccl compas`, the default; `--ccl paper` or `both`; the baseline "
        "has no CCL and is the same agent in both):"
    )
    w("")
    for c in meta.get("ccl", ("compas",)):
        w(sec.ccl_line(c))
    w("")
    w(
        f"**Wall time:** {timings.get('total_s', float('nan')):.1f} s in all "
        f"(grid {timings.get('grid_s', 0):.1f} s on {meta['workers']} worker(s), examples "
        f"{timings.get('examples_s', 0):.1f} s, database {timings.get('record_s', 0):.1f} s, "
        f"statistics {timings.get('stats_s', 0):.1f} s, "
        f"figures {timings.get('figures_s', 0):.1f} s)."
    )
    if db:
        ids = [i for per in db["sessions"].values() for i in per.values()]
        ex = "; ".join(
            f"{setting_label(s, with_ccl)}: " + ", ".join(f"({k}) run {v}" for k, v in per.items())
            for s, per in db.get("example_run_ids", {}).items()
        )
        w("")
        w(
            f"**Database:** {sec.database_text(db.get('db', ''))}; one summaries-only model "
            f"session per condition and setting (session ids {min(ids)}–{max(ids)}; the "
            "settings are in each session's config and run summary), example runs with frames "
            f"and model frames: {ex or 'none'}."
        )
    w("")
    w("## Claims of §4.2")
    w("")
    w("| # | claim (paper §4.2) | " + " | ".join(titles) + " |")
    w("|---|---|" + "---|" * len(settings))
    by_id = {s: {c["key"]: c for c in results[s]["claims"]} for s in settings}
    for c in results[settings[0]]["claims"]:
        cols = [
            f"{_verdict_md(by_id[s][c['key']]['verdict'])} — {by_id[s][c['key']]['summary']}"
            for s in settings
        ]
        w(f"| {claim_label(c)} | {c['claim']} | " + " | ".join(cols) + " |")
    w("")
    w(
        "Rows without a basis count strategy changes at the measure's default 10 ms steps, "
        "the simulation step of the authors' code (COMPAS `actr.py`); rows *(50 ms steps)* "
        "rule on the same claim with the changes counted at 50 ms steps (one ACT-R cycle), "
        "where a key must be down for about 0.3 s to count; rows "
        "*(monitor-triggered selections)* with the model's own strategy selections that "
        "action monitoring triggered (HL SoC below the threshold) in place of the changes in "
        "the input, SoC 150 ms before and 600 ms after each (model-internal; a person has "
        "none). The paper does not give its step length (docs/design.md §5)."
    )
    w("")
    distinct = "; ".join(
        f"{setting_label(s, with_ccl)}: "
        + ", ".join(
            f"{sec.level_short(k)} {v}"
            for k, v in sorted(
                results[s]["cells"].groupby("level_id")["n_distinct_runs"].max().items()
            )
        )
        for s in settings
    )
    w(
        "**Tests.** Two-sided Wilcoxon signed-rank tests, paired, within one setting. "
        "*Cells* (primary, decides the verdict): units are the grid cells the claim pools over "
        "(condition × level for claims 1–2, K × level for the threshold claims, threshold × "
        "level for the K claims), each averaged over its seeds. *Runs* (seeds × levels, "
        "reported too): units are single runs paired by level and seed. A directional claim "
        f"holds when the cell-level difference has the claimed sign and p < {ALPHA}. Crash "
        f"claims are *not testable* when fewer than {100 * MIN_CRASH_RATE:.0f} % of the "
        "compared runs crash at all. Why cells decide: the seeds of one cell share level and "
        "parameters, and where the model's noise is small or off they can repeat the same run, "
        "which a run-level test would count as independent evidence (distinct runs among the "
        f"seeds of a cell, at most — {distinct})."
    )
    w("")
    w("## Claims in detail")
    w("")
    for c in results[settings[0]]["claims"]:
        w(f"### Claim {claim_label(c)}: {c['claim']}")
        w("")
        for s in settings:
            cs = by_id[s][c["key"]]
            w(f"**{_title(s, with_ccl)}:** {_verdict_md(cs['verdict'])}. {cs['summary']}.")
            w("")
            for line in cs["test_lines"]:
                w(f"- {line}")
            if cs["extra"].get("parts"):
                parts = "; ".join(f"{k} — **{v}**" for k, v in cs["extra"]["parts"].items())
                w(f"- parts: {parts}")
            if cs["extra"].get("crash_note"):
                w(f"- crashes: {cs['extra']['crash_note']}")
            w("")
    w("## Effect of K per level")
    w("")
    w(
        "Full model, K ∈ {0.3, 0.5, 0.7}, one row per level × K. The three CCL thresholds are "
        "**pooled**: each seed gives one value per level and K, the mean over its three "
        f"threshold runs; mean ± 95 % CI (t) over the {n_seeds} seeds. Crashes and strategy "
        "changes are the shared measures that score participants too (docs/design.md §5); mean "
        "LL/HL SoC is the mean of the model's SoC trace over the run. Every number with SD and "
        "n: `k_effect.csv`."
    )
    w("")
    for s in settings:
        w(f"### {_title(s, with_ccl)}")
        w("")
        w(sec.k_effect_markdown(results[s]["k_effect"]))
        w("")
        w(sec.k_spread_line(results[s]["k_effect"]))
        w("")
    w("## Figures")
    w("")
    for s in settings:
        r, names = results[s], figure_names(*split_setting(s))
        label = setting_label(s, with_ccl)
        w(f"### {_title(s, with_ccl)}")
        w("")
        w(
            f"![Results ({label}): crashes, strategy changes and SoC]"
            f"({r['figures']['results'].name})"
        )
        w("")
        w(
            "*Results figure (after the paper's): left, the baseline's crashes and LL SoC; right, "
            "the full model by CCL threshold (x) and K (colour). Means over the six levels and "
            "all seeds; error bars: 95 % CI of the mean over seeds (t distribution, one value per "
            "seed = its six-level average). Strategy changes are the shared input measure; CCL "
            f"selections are the model's internal strategy choices (a person has none).* SVG: "
            f"`{names['results']}.svg`."
        )
        w("")
        w(f"![Example SoC dynamics ({label})]({r['figures']['dynamics'].name})")
        w("")
        ex_text = "; ".join(
            f"({e.panel}) {e.level_id}, {e.condition}, seed {e.seed}: "
            f"{int(e.result.crashes[0])} crash(es), {e.change_times.size} strategy change(s), "
            f"{len(e.result.selections[0])} CCL selection(s) "
            f"({' '.join(x['strategy'] for x in e.result.selections[0]) or '–'})"
            for e in r["examples"]
        )
        w(
            "*Example dynamics (after the paper's figure): LL SoC (blue), HL SoC (orange, 0.1 "
            "steps), the CCL threshold (dashed), strategy changes found by the input measure "
            "(green dotted), the CCL's strategy selections (purple triangles, named), crashes "
            "(red X), and the drift zone (shaded); below, the ship's lateral path with walls and "
            f"obstacles.* {ex_text}. SVG: `{names['dynamics']}.svg`."
        )
        w("")
    w("## Level-averaged results per condition")
    w("")
    w(
        f"Mean over six levels ± 95 % CI over {n_seeds} seeds (t). SoC before/after: runs with "
        "≥ 1 change."
    )
    w("")
    for s in settings:
        w(f"### {_title(s, with_ccl)}")
        w("")
        w(sec.condition_markdown(condition_table(results[s]["runs"])))
        w("")
    w("## Strategy changes at 50 ms steps and the model's monitor-triggered selections")
    w("")
    w(
        f"Mean over six levels ± 95 % CI over {n_seeds} seeds (t): strategy changes at 50 ms "
        "steps (one ACT-R cycle) and the SoC 150 ms before / 600 ms after them, and the model's "
        "own monitor-triggered selections with the SoC over the same windows (runs with ≥ 1 "
        "change or selection)."
    )
    w("")
    for s in settings:
        w(f"### {_title(s, with_ccl)}")
        w("")
        w(sec.condition_markdown(condition_table(results[s]["runs"]), EXTRA_MEASURES))
        w("")
    w("## Per level")
    w("")
    for s in settings:
        w(f"### {_title(s, with_ccl)}")
        w("")
        for measure, nd in PER_LEVEL:
            w(
                f"**{LABELS[measure]}** (mean over seeds; – = no run of the cell has a strategy "
                "change)"
                if "before" in measure or "after" in measure
                else f"**{LABELS[measure]}** (mean over seeds)"
            )
            w("")
            w(sec.level_markdown(results[s]["cells"], measure, nd))
            w("")
    w(
        "Every cell with mean, SD, 95 % CI half-width and n for every measure, per noise "
        "setting: `cells.csv`; every run, with its `noise` and `ccl` columns: `runs.csv`."
    )
    w("")
    w("## Limits of this comparison")
    w("")
    for s in settings:
        for line in sec.setting_limits(s, results[s], n_seeds):
            w(line)
    for line in sec.setting_comparisons(results):
        w(line)
    w(
        "- **Strategy changes (input measure) vs CCL selections.** The measure (docs/design.md "
        "§5) counts the onsets of held (≥ 6 × 10 ms, or 6 × 50 ms on the 50 ms basis) steering "
        "runs whose direction differs from the previous held run; the first held run, which "
        "leaves the straight lead-in, is not a change. A 10 ms step takes the key of the tick it "
        "starts in; a 50 ms step counts as a direction with a key down at least 2 ticks in 3. "
        "A CCL selection that keeps "
        "the ship on its path (e.g. `stay`) leaves no trace in the input, so the two counts "
        "differ; the paper's claims about strategy changes are judged on the measure, which is "
        "what a human study can observe."
    )
    w(
        "- **Why HL SoC sits above LL SoC (claim 1).** Eq. 7 raises HL by 0.1 whenever LL > HL "
        "but lowers it only when LL < HL − 0.1, so HL stays up to 0.1 above a slowly changing "
        "LL; HL ≥ LL follows largely from the update rule itself."
    )
    w("")
    paths["report"] = out / "report.md"
    paths["report"].write_text("\n".join(lines) + "\n", encoding="utf-8")
    return paths
