"""Descriptive tables of the paper study: cells, conditions and the effect of K.

Every spread here is the **95 % confidence interval of the mean over seeds** (t
distribution): the seed is the unit that varies the disturbance and the model's
noise. The tables are computed per setting (the caller passes one setting's runs);
their rows carry the setting in the ``noise`` and ``ccl`` columns when the runs do.
The claim tests live in :mod:`analysis.paper.stats`.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats
from soclab.analysis.paper.constants import MEASURES

#: The measures of the K-effect table (all shared measures of :mod:`analysis.measures`,
#: or the model's per-run means of the SoC traces it scores).
K_EFFECT_MEASURES = ("crashes", "strategy_changes", "mean_ll_soc", "mean_hl_soc")


def ci95(values: np.ndarray) -> float:
    """Half-width of the t-based 95 % CI of the mean (NaN for fewer than 2 values)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def describe(values: np.ndarray) -> dict[str, float]:
    """Mean, SD, 95 % CI half-width and n of the finite values."""
    v = np.asarray(values, dtype=float)
    ok = v[np.isfinite(v)]
    return {
        "mean": float(ok.mean()) if ok.size else float("nan"),
        "sd": float(ok.std(ddof=1)) if ok.size > 1 else float("nan"),
        "ci95": ci95(ok),
        "n": int(ok.size),
    }


def _with_noise(runs: pd.DataFrame, keys: list[str]) -> list[str]:
    return [c for c in ("noise", "ccl") if c in runs.columns] + keys


def cell_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (condition, level): mean, SD, 95 % CI half-width and n over seeds."""
    rows = []
    keys = _with_noise(runs, ["condition_index", "condition", "variant", "k", "threshold"])
    keys.append("level_id")
    for key, g in runs.groupby(keys, sort=True, dropna=False):
        row = dict(zip(keys, key, strict=True))
        row["n_seeds"] = int(g["seed_index"].nunique())
        row["n_distinct_runs"] = int(
            g[["crashes", "strategy_changes", "mean_ll_soc", "strategies"]]
            .drop_duplicates()
            .shape[0]
        )
        for m in MEASURES:
            for stat, v in describe(g[m].to_numpy()).items():
                row[f"{m}_{stat}"] = v
        rows.append(row)
    return pd.DataFrame(rows).sort_values(["condition_index", "level_id"]).reset_index(drop=True)


def seed_level_average(runs: pd.DataFrame) -> pd.DataFrame:
    """Per condition and seed: each measure averaged over the levels (NaN-skipping).

    This is the paper's "averaged over all six level situations", kept per seed so
    that the spread across seeds can be shown.
    """
    keys = ["condition_index", "condition", "variant", "k", "threshold", "seed_index"]
    return runs.groupby(keys, dropna=False)[list(MEASURES)].mean().reset_index()


def condition_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per condition: the level-averaged measures, mean/SD/95 % CI over seeds."""
    per_seed = seed_level_average(runs)
    rows = []
    keys = ["condition_index", "condition", "variant", "k", "threshold"]
    for key, g in per_seed.groupby(keys, sort=True, dropna=False):
        row = dict(zip(keys, key, strict=True))
        for m in MEASURES:
            for stat, v in describe(g[m].to_numpy()).items():
                row[f"{m}_{stat}"] = v
        rows.append(row)
    return pd.DataFrame(rows).sort_values("condition_index").reset_index(drop=True)


def k_effect_table(runs: pd.DataFrame) -> pd.DataFrame:
    """The effect of K per level: one row per (level, K) of the full model.

    The three CCL thresholds are **pooled**: each seed contributes one value per
    (level, K), the mean over the thresholds of its runs (the same seed meets every
    threshold, so pooling keeps the seed the unit); mean, SD, 95 % CI half-width and
    n are over those per-seed values. Measures: :data:`K_EFFECT_MEASURES`.
    """
    full = runs[runs["variant"] == "full"]
    seed_keys = _with_noise(full, ["level_index", "level_id", "k", "seed_index"])
    per_seed = full.groupby(seed_keys, sort=True)[list(K_EFFECT_MEASURES)].mean().reset_index()
    n_thr = full.groupby(seed_keys[:-1])["threshold"].nunique()
    rows = []
    keys = seed_keys[:-1]
    for key, g in per_seed.groupby(keys, sort=True):
        row = dict(zip(keys, key, strict=True))
        row["n_seeds"] = int(g["seed_index"].nunique())
        row["n_thresholds"] = int(n_thr.loc[key])
        for m in K_EFFECT_MEASURES:
            for stat, v in describe(g[m].to_numpy()).items():
                row[f"{m}_{stat}"] = v
        rows.append(row)
    cols = [*keys, "n_seeds", "n_thresholds"]
    cols += [f"{m}_{s}" for m in K_EFFECT_MEASURES for s in ("mean", "sd", "ci95", "n")]
    return pd.DataFrame(rows, columns=cols).sort_values(["level_index", "k"]).reset_index(drop=True)
