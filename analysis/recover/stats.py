"""What a recovery run reports: Pearson r, bias and RMSE per parameter (overall and by
range of the true value), the spread of r over replications, and the recommended
protocol size (docs/design.md §7).

Pearson r is undefined when either side has no variance (e.g. every recovered value
equal); it is then ``None``, never 0 or 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import pearsonr
from soclab.common.errors import BadInput


def pearson_r(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson r of two samples; ``None`` with fewer than 3 values or without variance."""
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(pearsonr(a, b).statistic)


#: Edges of the bins of the true value in which bias and RMSE are also reported.
RANGE_EDGES = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def recovery_stats(true: np.ndarray, est: np.ndarray) -> dict[str, Any]:
    """r, bias and RMSE per parameter and the correlation of the recovered parameters.

    ``by_range`` repeats bias and RMSE within bins of the true value (``RANGE_EDGES``):
    a parameter can be recovered well in one part of its range and not at all in
    another (K on the paper levels), which one r over the whole range hides.
    """
    out: dict[str, Any] = {}
    for j, name in enumerate(("k", "threshold")):
        err = est[:, j] - true[:, j]
        by_range = []
        for lo, hi in zip(RANGE_EDGES[:-1], RANGE_EDGES[1:], strict=True):
            inside = (true[:, j] >= lo) & ((true[:, j] < hi) | (hi == RANGE_EDGES[-1]))
            e = err[inside]
            by_range.append(
                {
                    "true_from": lo,
                    "true_to": hi,
                    "n": int(inside.sum()),
                    "bias": float(e.mean()) if e.size else None,
                    "rmse": float(np.sqrt(np.mean(e**2))) if e.size else None,
                }
            )
        out[name] = {
            "r": pearson_r(true[:, j], est[:, j]),
            "bias": float(err.mean()),
            "rmse": float(np.sqrt(np.mean(err**2))),
            "by_range": by_range,
        }
    out["r_recovered_k_threshold"] = pearson_r(est[:, 0], est[:, 1])
    return out


def r_pair(rec: dict[str, Any]) -> dict[str, float | None]:
    return {"k": rec["k"]["r"], "threshold": rec["threshold"]["r"]}


def across_replications(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per protocol size, estimator and parameter: mean, lowest and highest r over replications.

    A replication with an undefined r (None) makes the lowest None as well: a protocol
    is not sized on an r that could not be computed.
    """
    out = []
    for j, first in enumerate(runs[0]["by_reps"]):
        entry: dict[str, Any] = {"reps": first["reps"]}
        for key in ESTIMATORS.values():
            entry[key] = {}
            for name in ("k", "threshold"):
                vals = [run["by_reps"][j][key][name] for run in runs]
                ok = [v for v in vals if v is not None]
                entry[key][name] = {
                    "mean": float(np.mean(ok)) if ok else None,
                    "lowest": None if len(ok) < len(vals) else float(min(ok)),
                    "highest": float(max(ok)) if ok else None,
                    "all": vals,
                }
        out.append(entry)
    return out


def lowest_r_entries(summary: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``by_reps``-shaped entries whose r is the lowest over the replications."""
    return [
        {"reps": e["reps"]}
        | {
            key: {name: {"r": e[key][name]["lowest"]} for name in ("k", "threshold")}
            for key in ESTIMATORS.values()
        }
        for e in summary
    ]


#: Point estimates a recovery scores: the key of their statistics in each ``by_reps`` entry.
ESTIMATORS = {"posterior_mean": "recovery_posterior_mean", "map": "recovery"}


def recommend(
    by_reps: list[dict[str, Any]], target: float = 0.8, estimator: str = "posterior_mean"
) -> dict[str, Any]:
    """The smallest tried protocol with r ≥ target for both parameters, or say there is none.

    ``estimator`` names the point estimate whose r counts: the posterior mean (default)
    or the best lattice point (``map``). The posterior mean is the estimate for
    analyses across participants: where the likelihood is flat in K (K above about
    0.4 on the paper levels, model/NOTES.md "Identifiability of K"), the best lattice
    point is wherever the simulation noise puts the highest bump, while the
    posterior mean stays near the middle of the flat range, which is what minimises
    the expected squared error, the loss that r and RMSE measure.
    """
    if estimator not in ESTIMATORS:
        raise BadInput(f"estimator {estimator!r}: must be one of {', '.join(ESTIMATORS)}")
    key = ESTIMATORS[estimator]

    def r_of(entry: dict[str, Any], name: str) -> float | None:
        rec = entry.get(key, entry["recovery"] if estimator == "map" else None)
        return None if rec is None else rec[name]["r"]

    for entry in by_reps:
        rk, rt = r_of(entry, "k"), r_of(entry, "threshold")
        if rk is not None and rt is not None and rk >= target and rt >= target:
            return {
                "reps": entry["reps"],
                "met": True,
                "estimator": estimator,
                "note": f"r >= {target} for K and threshold ({estimator}) "
                f"at {entry['reps']} runs per level: r(K) = {rk:.2f}, r(T) = {rt:.2f}",
            }
    best = by_reps[-1] if by_reps else None
    note = f"no tried protocol reaches r >= {target} for both parameters ({estimator})"
    if best:
        rk, rt = r_of(best, "k"), r_of(best, "threshold")
        note += f"; at {best['reps']} runs per level r(K) = {format_r(rk)}, r(T) = {format_r(rt)}"
    return {"reps": None, "met": False, "estimator": estimator, "note": note}


def format_r(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"
