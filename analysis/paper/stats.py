"""Cell tables and the tests of the paper's qualitative claims (Kahl et al. 2021, §4.2).

**Units and tests.** Every comparison is paired: conditions meet the same seeds on
a level (common random numbers), so two conditions are compared on the same
(level, seed) runs, and two measures of one run (HL vs LL SoC, SoC before vs
after a change) on the same run. Each comparison is tested twice with the
two-sided Wilcoxon signed-rank test (zero differences dropped, ``zero_method=
"wilcox"``):

* **cell level (primary, decides the verdict):** the units are the grid cells
  that the claim pools over (e.g. K × level for a threshold effect), each the mean
  over its seeds. Five of the six levels are deterministic, so the seeds of a cell
  differ only by the model's own noise; where that is small (e.g. ``--no-noise``)
  seeds repeat the same run, and a test over seeds would count those copies as
  independent evidence. The cell test does not.
* **run level (seeds × levels, reported):** the units are single (level, seed)
  runs — what the brief asked for, and what a study with noisy agents would use.

A claim that something *increases/decreases* **holds** when the cell-level mean
difference has the claimed sign and p < 0.05. A claim that something does *not*
decrease crashes holds when crashes are not significantly lower. Crash claims are
**not testable** when fewer than 5 % of the compared runs crash at all (the model
rarely crashes: see ``model/NOTES.md``, known limits) — reported with the numbers.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import pandas as pd
from soclab.analysis.paper.constants import KS, THRESHOLDS
from soclab.analysis.paper.wilcoxon import wilcoxon

ALPHA = 0.05
#: Below this fraction of runs with any crash, crash claims are not testable.
MIN_CRASH_RATE = 0.05

CLAIMS = {
    1: "HL SoC is above LL SoC in most configurations.",
    2: "SoC is lower before a strategy change than after it (in most situations).",
    3: "A higher CCL threshold gives more strategy changes and higher LL and HL SoC, "
    "but not fewer crashes.",
    4: "A higher K gives fewer strategy changes.",
    5: "K = 0.5 gives the fewest crashes.",
    6: "Strategy changes raise SoC but do not reduce crashes per se.",
    7: "(additional) A higher K increases the positive impact of strategy changes on "
    "posterior LL and HL SoC.",
}


# ------------------------------------------------------------------------ tests
def _pivot(
    runs: pd.DataFrame, measure: str, index: list[str], column: str, levels: list[float]
) -> pd.DataFrame:
    """Means of ``measure`` by ``index`` × ``column``, with a (NaN) column for each of
    ``levels`` even where no run has a value (a measure that counted nothing)."""
    table = runs.pivot_table(index=index, columns=column, values=measure, aggfunc="mean")
    return table.reindex(columns=sorted(set(table.columns) | set(levels)))


def compare_conditions(
    runs: pd.DataFrame,
    measure: str,
    factor: str,
    level_a: float,
    level_b: float,
    other: str,
) -> dict[str, Any]:
    """Paired test of ``measure`` at ``factor == level_a`` vs ``level_b`` (full model only).

    Cells pair on (``other`` factor, level); runs on (``other``, level, seed).
    """
    full = runs[runs["variant"] == "full"]
    cells = _pivot(full, measure, [other, "level_id"], factor, [level_a, level_b])
    per_run = _pivot(full, measure, [other, "level_id", "seed_index"], factor, [level_a, level_b])
    return {
        "measure": measure,
        "a": f"{factor}={level_a:g}",
        "b": f"{factor}={level_b:g}",
        "cells": wilcoxon(cells[level_a], cells[level_b]),
        "runs": wilcoxon(per_run[level_a], per_run[level_b]),
    }


def compare_measures(runs: pd.DataFrame, a: str, b: str) -> dict[str, Any]:
    """Paired test of two measures of the same runs (full model), by cell and by run."""
    full = runs[runs["variant"] == "full"]
    cells = full.groupby(["condition", "level_id"])[[a, b]].mean()
    return {
        "measure": f"{a} vs {b}",
        "a": a,
        "b": b,
        "cells": wilcoxon(cells[a], cells[b]),
        "runs": wilcoxon(full[a], full[b]),
    }


def _means_by(runs: pd.DataFrame, measure: str, factor: str) -> dict[str, float]:
    full = runs[runs["variant"] == "full"]
    return {
        f"{v:g}": float(full.loc[full[factor] == v, measure].mean())
        for v in sorted(full[factor].unique())
    }


def _fmt_p(p: float) -> str:
    if p is None or not np.isfinite(p):
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def _holds_increase(test: dict[str, Any], sign: int) -> bool:
    c = test["cells"]
    return bool(np.isfinite(c["mean_diff"]) and sign * c["mean_diff"] > 0 and c["p"] < ALPHA)


def _crash_rate(runs: pd.DataFrame) -> float:
    return float((runs["crashes"] > 0).mean()) if len(runs) else 0.0


def _test_line(t: dict[str, Any]) -> str:
    c, r = t["cells"], t["runs"]
    return (
        f"{t['measure']}: {t['a']} {c['mean_a']:.3f} vs {t['b']} {c['mean_b']:.3f} "
        f"(cells: n={c['n']}, {c['n_nonzero']} differ, p={_fmt_p(c['p'])}; "
        f"runs: n={r['n']}, {r['n_nonzero']} differ, p={_fmt_p(r['p'])})"
    )


# ----------------------------------------------------------------------- claims
def evaluate_claims(runs: pd.DataFrame) -> list[dict[str, Any]]:
    """Each claim of §4.2 with its tests, a verdict and a one-line summary of numbers."""
    full = runs[runs["variant"] == "full"]
    kmin, kmax = min(KS), max(KS)
    tmin, tmax = min(THRESHOLDS), max(THRESHOLDS)
    crash_rate = _crash_rate(full)
    crash_testable = crash_rate >= MIN_CRASH_RATE
    crash_note = (
        f"{100 * crash_rate:.1f} % of full-model runs crash at all "
        f"(mean {full['crashes'].mean():.3f} crashes per run; "
        f"baseline {runs.loc[runs['variant'] == 'baseline', 'crashes'].mean():.3f})"
    )
    claims: list[dict[str, Any]] = []

    def add(cid: int, verdict: str, summary: str, tests: list, extra: dict | None = None) -> None:
        claims.append(
            {
                "id": cid,
                "claim": CLAIMS[cid],
                "verdict": verdict,
                "summary": summary,
                "tests": tests,
                "extra": extra or {},
            }
        )

    # 1 HL above LL
    t1 = compare_measures(runs, "mean_hl_soc", "mean_ll_soc")
    cond = full.groupby("condition")[["mean_hl_soc", "mean_ll_soc"]].mean()
    n_above = int((cond["mean_hl_soc"] > cond["mean_ll_soc"]).sum())
    ok1 = n_above > len(cond) / 2 and _holds_increase(t1, +1)
    add(
        1,
        "holds" if ok1 else "does not hold",
        f"HL > LL in {n_above}/{len(cond)} configurations (averaged over levels) and in "
        f"{100 * t1['cells']['frac_a_gt_b']:.0f} % of condition×level cells; mean HL "
        f"{t1['cells']['mean_a']:.3f} vs LL {t1['cells']['mean_b']:.3f}, "
        f"Wilcoxon over cells p={_fmt_p(t1['cells']['p'])}",
        [t1],
        {"configurations_hl_above_ll": n_above, "configurations": len(cond)},
    )

    # 2 before < after
    t2 = [
        compare_measures(runs, "ll_soc_after", "ll_soc_before"),
        compare_measures(runs, "hl_soc_after", "hl_soc_before"),
    ]
    # "in most situations": more cells higher after than lower after (equal cells, e.g.
    # SoC saturated at 1 on a level without disturbance, cannot differ) and p < ALPHA
    ok2 = all(
        _holds_increase(t, +1) and t["cells"]["frac_a_gt_b"] > t["cells"]["frac_a_lt_b"] for t in t2
    )
    parts = []
    for t, name in zip(t2, ("LL", "HL"), strict=True):
        c = t["cells"]
        if c["n"] == 0:
            # No run of the grid has a counted change (a measure whose minimum held run
            # no press reaches counts none): there is no "before" or "after" to compare.
            parts.append(f"{name}: no condition×level cell has a strategy change")
            continue
        hi, lo = round(c["frac_a_gt_b"] * c["n"]), round(c["frac_a_lt_b"] * c["n"])
        parts.append(
            f"{name}: before {c['mean_b']:.3f} → after {c['mean_a']:.3f}; of {c['n']} "
            f"condition×level cells with changes, higher after in {hi}, lower in {lo}, "
            f"equal in {c['n'] - hi - lo}; p={_fmt_p(c['p'])}"
        )
    testable2 = all(t["cells"]["n"] > 0 for t in t2)
    v2 = ("holds" if ok2 else "does not hold") if testable2 else "not testable"
    add(2, v2, "; ".join(parts), t2)

    # 3 higher threshold
    t3 = [
        compare_conditions(runs, m, "threshold", tmax, tmin, "k")
        for m in (
            "strategy_changes",
            "mean_ll_soc",
            "mean_hl_soc",
            "crashes",
            "strategy_selections",
        )
    ]
    more_changes = _holds_increase(t3[0], +1)
    higher_ll = _holds_increase(t3[1], +1)
    higher_hl = _holds_increase(t3[2], +1)
    fewer_crashes = t3[3]["cells"]["mean_diff"] < 0 and t3[3]["cells"]["p"] < ALPHA
    more_selections = _holds_increase(t3[4], +1)
    sub = {
        "more strategy changes": "holds" if more_changes else "does not hold",
        "(model-internal) more CCL strategy selections": (
            "holds" if more_selections else "does not hold"
        ),
        "higher LL SoC": "holds" if higher_ll else "does not hold",
        "higher HL SoC": "holds" if higher_hl else "does not hold",
        "not fewer crashes": (
            "not testable"
            if not crash_testable
            else ("does not hold" if fewer_crashes else "holds")
        ),
    }
    positive = [more_changes, higher_ll, higher_hl]
    v3 = "holds" if all(positive) else ("partly holds" if any(positive) else "does not hold")
    if v3 == "holds" and not crash_testable:
        v3 = "holds (crash part not testable)"
    add(
        3,
        v3,
        "; ".join(f"{k}: {v}" for k, v in sub.items())
        + f". Means by threshold — changes {_round(_means_by(runs, 'strategy_changes', 'threshold'))}, "
        f"LL {_round(_means_by(runs, 'mean_ll_soc', 'threshold'), 4)}, "
        f"HL {_round(_means_by(runs, 'mean_hl_soc', 'threshold'), 4)}, "
        f"crashes {_round(_means_by(runs, 'crashes', 'threshold'))}, "
        f"CCL selections {_round(_means_by(runs, 'strategy_selections', 'threshold'))}",
        t3,
        {"parts": sub, "crash_note": crash_note},
    )

    # 4 higher K -> fewer changes
    t4 = [
        compare_conditions(runs, m, "k", kmax, kmin, "threshold")
        for m in ("strategy_changes", "strategy_selections")
    ]
    ok4 = _holds_increase(t4[0], -1)
    add(
        4,
        "holds" if ok4 else "does not hold",
        f"strategy changes by K {_round(_means_by(runs, 'strategy_changes', 'k'))} "
        f"(K={kmax:g} vs {kmin:g}: p={_fmt_p(t4[0]['cells']['p'])} over cells, "
        f"{t4[0]['cells']['n_nonzero']}/{t4[0]['cells']['n']} cells differ); "
        f"CCL selections by K {_round(_means_by(runs, 'strategy_selections', 'k'))} "
        f"(p={_fmt_p(t4[1]['cells']['p'])})",
        t4,
    )

    # 5 K = 0.5 fewest crashes
    t5 = [
        compare_conditions(runs, "crashes", "k", 0.5, other_k, "threshold")
        for other_k in KS
        if other_k != 0.5
    ]
    by_k = _means_by(runs, "crashes", "k")
    lowest = min(by_k, key=lambda k: by_k[k])
    ok5 = lowest == "0.5" and all(
        t["cells"]["mean_diff"] < 0 and t["cells"]["p"] < ALPHA for t in t5
    )
    v5 = "not testable" if not crash_testable else ("holds" if ok5 else "does not hold")
    add(
        5,
        v5,
        f"crashes per run by K {_round(by_k, 3)}; "
        + "; ".join(f"{t['a']} vs {t['b']}: p={_fmt_p(t['cells']['p'])}" for t in t5)
        + f". {crash_note}",
        t5,
    )

    # 6 changes raise SoC, but do not reduce crashes per se
    glm = crash_glm(full)
    raise_soc = ok2
    reduces = glm["coef"] is not None and glm["coef"] < 0 and glm["p"] < ALPHA
    if not testable2:
        v6 = "not testable: no strategy change to compare SoC around"
    elif not crash_testable:
        v6 = ("holds" if raise_soc else "does not hold") + " for SoC; crash part not testable"
    else:
        v6 = "holds" if raise_soc and not reduces else "does not hold"
    add(
        6,
        v6,
        f"SoC after vs before a change: see claim 2 ({'higher after' if raise_soc else 'not reliably higher after'}); "
        f"crashes vs strategy changes: {glm['text']}. {crash_note}",
        t2,
        {"glm": glm},
    )

    # 7 (additional) higher K -> larger SoC gain after changes
    gains = runs.assign(
        ll_soc_gain=runs["ll_soc_after"] - runs["ll_soc_before"],
        hl_soc_gain=runs["hl_soc_after"] - runs["hl_soc_before"],
    )
    t7 = [
        compare_conditions(gains, m, "k", kmax, kmin, "threshold")
        for m in ("ll_soc_gain", "hl_soc_gain")
    ]
    ok7 = all(_holds_increase(t, +1) for t in t7)
    testable7 = all(t["cells"]["n"] > 0 for t in t7)
    add(
        7,
        ("holds" if ok7 else "does not hold") if testable7 else "not testable",
        "; ".join(
            f"{t['measure']}: K={kmax:g} {t['cells']['mean_a']:.3f} vs K={kmin:g} "
            f"{t['cells']['mean_b']:.3f}, p={_fmt_p(t['cells']['p'])}"
            for t in t7
        ),
        t7,
    )
    for c in claims:
        c["test_lines"] = [_test_line(t) for t in c["tests"]]
    return claims


def _round(d: dict[str, float], nd: int = 2) -> str:
    return "{" + ", ".join(f"{k}: {v:.{nd}f}" for k, v in d.items()) + "}"


def crash_glm(full: pd.DataFrame) -> dict[str, Any]:
    """Poisson GLM of crashes on strategy changes with level fixed effects.

    Only levels with at least one crash enter (a level without any has an infinite
    negative effect); standard errors are cluster-robust by condition × level cell.
    """
    import statsmodels.formula.api as smf

    crashed_levels = full.groupby("level_id")["crashes"].sum()
    use = full[full["level_id"].isin(crashed_levels[crashed_levels > 0].index)].copy()
    if use.empty or use["strategy_changes"].nunique() < 2:
        return {
            "coef": None,
            "p": float("nan"),
            "rate_ratio": None,
            "n": int(len(use)),
            "text": "no crashes to model" if use.empty else "strategy changes do not vary",
        }
    use["cell"] = use["condition"] + "|" + use["level_id"]
    formula = "crashes ~ strategy_changes" + (
        " + C(level_id)" if use["level_id"].nunique() > 1 else ""
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        codes = pd.factorize(use["cell"])[0]
        fit = smf.glm(
            formula, data=use, family=__import__("statsmodels.api").api.families.Poisson()
        ).fit(cov_type="cluster", cov_kwds={"groups": codes})
    coef = float(fit.params["strategy_changes"])
    p = float(fit.pvalues["strategy_changes"])
    return {
        "coef": coef,
        "p": p,
        "rate_ratio": math.exp(coef),
        "n": int(len(use)),
        "levels": sorted(use["level_id"].unique().tolist()),
        "text": (
            f"Poisson GLM (levels with crashes: {', '.join(sorted(use['level_id'].unique()))}; "
            f"n={len(use)} runs): rate ratio {math.exp(coef):.2f} per strategy change, "
            f"p={_fmt_p(p)} (cluster-robust by cell)"
        ),
    }
