"""The paired test every claim of the paper study uses (analysis/paper/stats.py)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy import stats


def wilcoxon(a: Any, b: Any) -> dict[str, Any]:
    """Two-sided paired Wilcoxon signed-rank test of a vs b (NaN pairs and zeros dropped)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    d = a - b
    nz = int(np.count_nonzero(np.abs(d) > 1e-12))
    out: dict[str, Any] = {
        "n": int(a.size),
        "n_nonzero": nz,
        "mean_a": float(a.mean()) if a.size else float("nan"),
        "mean_b": float(b.mean()) if b.size else float("nan"),
        "mean_diff": float(d.mean()) if d.size else float("nan"),
        "frac_a_gt_b": float(np.mean(d > 1e-12)) if d.size else float("nan"),
        "frac_a_lt_b": float(np.mean(d < -1e-12)) if d.size else float("nan"),
        "statistic": None,
        "p": 1.0 if a.size else float("nan"),
    }
    if nz >= 1:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.wilcoxon(np.where(np.abs(d) > 1e-12, d, 0.0), zero_method="wilcox")
        out["statistic"] = float(res.statistic)
        out["p"] = float(res.pvalue)
    return out
