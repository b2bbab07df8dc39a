"""Parameter and model recovery on the real protocol (SPEC §7).

Synthetic participants are simulated by the model with known parameters and pushed
through the same fitting pipeline as real participants (:func:`analysis.fit.fit_observed`
with the same CRN simulation bank, likelihood and optimiser):

* **Design.** ``n`` full-model participants with (K, T) from a scrambled Latin
  hypercube on [0, 1]² (``scipy.stats.qmc.LatinHypercube``, seeded), plus
  ``n_baseline`` baseline participants (dynamic K, no CCL) for model recovery.
* **Protocol.** The six paper levels × ``reps`` runs per level. Each synthetic
  participant gets its own seeds, disjoint from the fit's CRN seeds (otherwise the
  fit would meet exactly the realisations that made the data).
* **Parameter recovery.** Per parameter: Pearson r between true and recovered, bias
  (mean recovered − true), RMSE; and the correlation between recovered K and T
  (a trade-off between them shows here). A scatter plot per parameter is written.
* **Model recovery.** Each synthetic participant is fitted by the full model and
  scored by the baseline; the one with lower AIC is "selected". The confusion
  matrix counts generating model × selected model.
* **Statistics.** ``settings.stats`` (``--stats``) chooses what the fit scores: the
  counts (default) or the counts and the drift excursion (:mod:`analysis.fit`). The
  synthetic participants carry both, from the same runs.
* **Sizing.** With several ``reps`` values (e.g. ``--reps 1,3,10``) the same
  participants (same parameters) are simulated and refitted at each protocol
  size, so one can read how r grows with the repetitions per level.

Pearson r is undefined when either side has no variance (e.g. every recovered value
equal); it is then reported as ``None`` with a note, never as 0 or 1.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis.fit import BASELINE, FitSettings, SimBank, fit_observed, synthetic_batch
from levels.errors import BadInput


def design(n: int, seed: int) -> np.ndarray:
    """(n, 2) true (K, T) from a seeded scrambled Latin hypercube on [0, 1]²."""
    from scipy.stats import qmc

    if n < 1:
        raise BadInput(f"--n {n}: must be >= 1")
    sampler = qmc.LatinHypercube(
        d=2, rng=np.random.default_rng(np.random.SeedSequence([seed, 0xD5]))
    )
    return sampler.random(n)


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def recovery_stats(true: np.ndarray, est: np.ndarray) -> dict[str, Any]:
    """r, bias and RMSE per parameter and the correlation of the recovered parameters."""
    out: dict[str, Any] = {}
    for j, name in enumerate(("k", "threshold")):
        err = est[:, j] - true[:, j]
        out[name] = {
            "r": _pearson(true[:, j], est[:, j]),
            "bias": float(err.mean()),
            "rmse": float(np.sqrt(np.mean(err**2))),
        }
    out["r_recovered_k_threshold"] = _pearson(est[:, 0], est[:, 1])
    return out


def run_recovery(
    n: int = 50,
    reps: Sequence[int] = (1, 3),
    *,
    n_baseline: int | None = None,
    settings: FitSettings | None = None,
    level_ids: Sequence[str] | None = None,
    seed: int = 7,
    scheduler: str | None = None,
    workers: int | None = None,
    out_dir: str | Path | None = None,
    precompute: bool = True,
) -> dict[str, Any]:
    """Simulate, fit and summarise; see the module docstring. Returns a JSON-ready dict."""
    from analysis.scaleout import TaskRunner
    from levels.registry import PAPER_LEVELS
    from model.params import ModelParams

    s = (settings or FitSettings()).validated()
    reps = [int(r) for r in reps]
    if not reps or min(reps) < 1:
        raise BadInput(f"--reps {reps}: every value must be >= 1")
    level_ids = list(level_ids or PAPER_LEVELS)
    n_base = max(2, n // 5) if n_baseline is None else int(n_baseline)
    truth = design(n, seed)
    t0 = time.perf_counter()
    doc: dict[str, Any] = {
        "n": n,
        "n_baseline": n_base,
        "levels": level_ids,
        "reps": reps,
        "design": "scrambled Latin hypercube on [0,1]^2",
        "design_seed": seed,
        "settings": s.__dict__,
        "by_reps": [],
    }
    with TaskRunner(scheduler, workers) as runner:
        bank = SimBank(level_ids, s.sim_reps, s.seed, runner)
        if precompute:
            bank.precompute_lattice()
        for r in reps:
            est = np.zeros_like(truth)
            sd = np.zeros_like(truth)
            confusion = {"full": {"full": 0, BASELINE: 0}, BASELINE: {"full": 0, BASELINE: 0}}
            rows = []
            names = [f"syn-full-{i}" for i in range(n)] + [f"syn-base-{i}" for i in range(n_base)]
            params = [ModelParams.full(k=float(k), threshold=float(t)) for k, t in truth]
            params += [ModelParams.baseline()] * n_base
            observed = synthetic_batch(names, params, level_ids, r, seed, runner)
            for i, obs in enumerate(observed):
                res = fit_observed(obs, bank, s)
                if i < n:
                    k, t = truth[i]
                    est[i] = (res.k, res.threshold)
                    sd[i] = (res.uncertainty["k"]["sd"], res.uncertainty["threshold"]["sd"])
                    confusion["full"][res.preferred] += 1
                    rows.append(
                        {
                            "true_k": float(k),
                            "true_threshold": float(t),
                            "k": res.k,
                            "threshold": res.threshold,
                        }
                    )
                else:
                    confusion[BASELINE][res.preferred] += 1
            entry = {
                "reps": r,
                "recovery": recovery_stats(truth, est),
                "mean_posterior_sd": {
                    "k": float(sd[:, 0].mean()),
                    "threshold": float(sd[:, 1].mean()),
                },
                "model_confusion": confusion,
                "participants": rows,
            }
            if out_dir is not None:
                entry["scatter_png"] = _scatter(
                    truth, est, Path(out_dir) / f"recovery_reps{r}.png", r
                )
            doc["by_reps"].append(entry)
        doc["backend"] = runner.backend
    doc["n_simulated_runs"] = bank.n_simulated_runs
    doc["lattice_points_simulated"] = len(bank)
    doc["seconds"] = time.perf_counter() - t0
    doc["recommendation"] = recommend(doc["by_reps"])
    return doc


def recommend(by_reps: list[dict[str, Any]], target: float = 0.8) -> dict[str, Any]:
    """The smallest tried protocol with r ≥ target for both parameters, or say there is none."""
    for entry in by_reps:
        rk = entry["recovery"]["k"]["r"]
        rt = entry["recovery"]["threshold"]["r"]
        if rk is not None and rt is not None and rk >= target and rt >= target:
            return {
                "reps": entry["reps"],
                "met": True,
                "note": f"r >= {target} for K and threshold",
            }
    best = by_reps[-1] if by_reps else None
    note = f"no tried protocol reaches r >= {target} for both parameters" + (
        f"; at {best['reps']} reps per level r(K) = {best['recovery']['k']['r']}, "
        f"r(T) = {best['recovery']['threshold']['r']}"
        if best
        else ""
    )
    return {"reps": None, "met": False, "note": note}


def _scatter(truth: np.ndarray, est: np.ndarray, path: Path, reps: int) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(8, 4), constrained_layout=True)
    for j, (ax, name) in enumerate(zip(axes, ("K", "CCL threshold"), strict=True)):
        ax.scatter(truth[:, j], est[:, j], s=14, alpha=0.7)
        ax.plot([0, 1], [0, 1], "k--", lw=0.8)
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(f"true {name}")
        ax.set_ylabel(f"recovered {name}")
        r = _pearson(truth[:, j], est[:, j])
        ax.set_title(f"{name}: r = {'n/a' if r is None else f'{r:.2f}'}")
    fig.suptitle(f"Parameter recovery, 6 levels x {reps} reps, n = {truth.shape[0]}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
