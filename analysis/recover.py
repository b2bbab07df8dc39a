"""Parameter and model recovery on the real protocol (docs/design.md §7).

Synthetic participants are simulated by the model with known parameters and pushed
through the same fitting pipeline as real participants (:func:`analysis.fit.fit_observed`
with the same CRN simulation bank, likelihood and optimiser):

* **Design.** ``n`` full-model participants with (K, T) from a scrambled Latin
  hypercube on [0, 1]² (``scipy.stats.qmc.LatinHypercube``, seeded), plus
  ``n_baseline`` baseline participants (dynamic K, no CCL) for model recovery.
* **Protocol.** The levels (``level_ids``, ``--levels``; default the six paper
  levels) × ``reps`` runs per level. Each synthetic participant gets its own seeds,
  disjoint from the fit's CRN seeds (otherwise the fit would meet exactly the
  realisations that made the data).
* **Parameter recovery.** Per parameter: Pearson r between true and recovered, bias
  (mean recovered − true), RMSE, and bias and RMSE within bins of the true value
  (``by_range``); and the correlation between recovered K and T (a trade-off
  between them shows here). All of it twice: for the fit's best lattice point
  (``recovery``) and for its posterior mean (``recovery_posterior_mean``); see
  :func:`recommend` for why the posterior mean is the one a protocol is sized by.
  A scatter plot per protocol size shows both.
* **Model recovery.** Each synthetic participant is fitted by the full model and
  scored by the baseline; the one with lower AIC is "selected". The confusion
  matrix counts generating model × selected model.
* **Statistics.** ``settings.stats`` (``--stats``) chooses what the fit scores: the
  counts (default) or the counts and the drift excursion (:mod:`analysis.fit`). The
  synthetic participants carry both, from the same runs.
* **Ratings** (``--stats counts+ratings``, optionally on a study's trial levels with
  ``study``): each synthetic participant also has a true peak weight and response
  mapping, and r, bias and RMSE of those are reported too
  (:mod:`analysis.recover_ratings`).
* **Sizing.** With several ``reps`` values (e.g. ``--reps 1,3,10``) the same
  participants (same parameters) are simulated and refitted at each protocol
  size, so one can read how r grows with the repetitions per level.

Pearson r is undefined when either side has no variance (e.g. every recovered value
equal); it is then reported as ``None`` with a note, never as 0 or 1.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from soclab.analysis.fit import BASELINE, FitSettings, SimBank, fit_observed, synthetic_batch
from soclab.common.errors import BadInput


def design(n: int, seed: int, dims: int = 2) -> np.ndarray:
    """(n, dims) points of a seeded scrambled Latin hypercube on [0, 1]^dims (K, T first)."""
    from scipy.stats import qmc

    if n < 1:
        raise BadInput(f"--n {n}: must be >= 1")
    sampler = qmc.LatinHypercube(
        d=dims, rng=np.random.default_rng(np.random.SeedSequence([seed, 0xD5]))
    )
    return sampler.random(n)


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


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
            "r": _pearson(true[:, j], est[:, j]),
            "bias": float(err.mean()),
            "rmse": float(np.sqrt(np.mean(err**2))),
            "by_range": by_range,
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
    replications: int = 1,
    scheduler: str | None = None,
    workers: int | None = None,
    out_dir: str | Path | None = None,
    precompute: bool = True,
    progress: bool = False,
    study: str | None = None,
) -> dict[str, Any]:
    """Simulate, fit and summarise; see the module docstring. Returns a JSON-ready dict.

    With ``replications`` > 1 the whole recovery is repeated with new participants
    (design seed ``seed + i``) and new CRN seeds (fit seed ``settings.seed + i``);
    ``by_reps`` holds the first replication in full, ``across_replications`` the
    spread of r over all of them, and the recommendation is sized by the lowest r.
    ``progress``: tqdm bars on stderr for the simulation tasks and the fits.
    """
    from soclab.analysis.scaleout import TaskRunner
    from soclab.common.progress import bar
    from soclab.levels.registry import PAPER_LEVELS

    s = (settings or FitSettings()).validated()
    reps = [int(r) for r in reps]
    if not reps or min(reps) < 1:
        raise BadInput(f"--reps {reps}: every value must be >= 1")
    if replications < 1:
        raise BadInput(f"--replications {replications}: must be >= 1")
    texts: dict[str, str] = {}
    if study is not None:
        from soclab.analysis.recover_ratings import study_levels

        if level_ids:
            raise BadInput("recover: give --levels or --study, not both")
        level_ids, texts = study_levels(study)
    level_ids = list(level_ids or PAPER_LEVELS)
    n_base = max(2, n // 5) if n_baseline is None else int(n_baseline)
    t0 = time.perf_counter()
    doc: dict[str, Any] = {
        "n": n,
        "n_baseline": n_base,
        "levels": level_ids,
        "study": study,
        "reps": reps,
        "design": "scrambled Latin hypercube on [0,1]^2",
        "design_seed": seed,
        "settings": s.__dict__,
        "replications": replications,
        "by_reps": [],
        "replication_runs": [],
    }
    n_simulated = n_points = 0
    fitted = bar(
        progress, total=replications * len(reps) * (n + n_base), desc="recover: fits", unit="fit"
    )
    with (
        fitted,
        TaskRunner(scheduler, workers, "recover: simulations" if progress else None) as runner,
    ):
        for i in range(replications):
            s_i = replace(s, seed=s.seed + i)
            truth = design(n, seed + i)
            bank = SimBank(level_ids, s_i.sim_reps, s_i.seed, runner, level_texts=texts)
            if precompute:
                bank.precompute_lattice()
            by_reps = [
                _recover_at(
                    r,
                    truth,
                    n_base,
                    level_ids,
                    seed + i,
                    s_i,
                    bank,
                    runner,
                    out_dir if i == 0 else None,
                    fitted,
                    texts,
                )  # fmt: skip
                for r in reps
            ]
            if i == 0:
                doc["by_reps"] = by_reps
            doc["replication_runs"].append(
                {
                    "fit_seed": s_i.seed,
                    "design_seed": seed + i,
                    "by_reps": [
                        {"reps": e["reps"]} | {key: _r_pair(e[key]) for key in ESTIMATORS.values()}
                        for e in by_reps
                    ],
                }
            )
            n_simulated += bank.n_simulated_runs
            n_points += len(bank)
        doc["backend"] = runner.backend
    doc["n_simulated_runs"] = n_simulated
    doc["lattice_points_simulated"] = n_points
    doc["seconds"] = time.perf_counter() - t0
    doc["across_replications"] = across_replications(doc["replication_runs"])
    basis = doc["by_reps"] if replications == 1 else lowest_r_entries(doc["across_replications"])
    doc["recommendation"] = recommend(basis) | {
        "stats": s.stats,
        "levels": level_ids,
        "basis": "one replication"
        if replications == 1
        else f"lowest r of {replications} replications",
    }
    return doc


def _recover_at(
    r: int,
    truth: np.ndarray,
    n_base: int,
    level_ids: list[str],
    seed: int,
    s: FitSettings,
    bank: SimBank,
    runner: Any,
    out_dir: str | Path | None,
    fitted: Any = None,
    texts: dict[str, str] | None = None,
) -> dict[str, Any]:
    """One protocol size: simulate the synthetic participants with r runs per level and fit them."""
    from soclab.analysis import recover_ratings as rr
    from soclab.model.params import ModelParams

    n = truth.shape[0]
    est = np.zeros_like(truth)
    post_mean = np.zeros_like(truth)
    sd = np.zeros_like(truth)
    confusion = {"full": {"full": 0, BASELINE: 0}, BASELINE: {"full": 0, BASELINE: 0}}
    rows = []
    names = [f"syn-full-{i}" for i in range(n)] + [f"syn-base-{i}" for i in range(n_base)]
    params = [ModelParams.full(k=float(k), threshold=float(t)) for k, t in truth]
    params += [ModelParams.baseline()] * n_base
    observed = synthetic_batch(names, params, level_ids, r, seed, runner, level_texts=texts)
    rating_true: list[dict[str, float]] = []
    rating_est: list[dict[str, float]] = []
    if s.use_ratings:
        units = design(len(names), seed + 0x7A7, dims=3)
        mappings = rr.give_ratings(observed, units, seed)
        rating_true = [rr.true_values(m) for m in mappings[:n]]
    for i, obs in enumerate(observed):
        res = fit_observed(obs, bank, s)
        if s.use_ratings and i < n:
            rating_est.append(rr.estimates(res.ratings))
        if fitted is not None:
            fitted.update()
        if i >= n:
            confusion[BASELINE][res.preferred] += 1
            continue
        k, t = truth[i]
        u = res.uncertainty
        est[i] = (res.k, res.threshold)
        post_mean[i] = (u["k"]["posterior_mean"], u["threshold"]["posterior_mean"])
        sd[i] = (u["k"]["sd"], u["threshold"]["sd"])
        confusion["full"][res.preferred] += 1
        rows.append(
            {
                "true_k": float(k),
                "true_threshold": float(t),
                "k": res.k,
                "threshold": res.threshold,
                "posterior_mean_k": float(post_mean[i, 0]),
                "posterior_mean_threshold": float(post_mean[i, 1]),
            }
        )
    entry = {
        "reps": r,
        "recovery": recovery_stats(truth, est),
        "recovery_posterior_mean": recovery_stats(truth, post_mean),
        "mean_posterior_sd": {"k": float(sd[:, 0].mean()), "threshold": float(sd[:, 1].mean())},
        "model_confusion": confusion,
        "participants": rows,
    }
    if s.use_ratings:
        entry["ratings_recovery"] = rr.rating_recovery(rating_true, rating_est)
        for row, t, e in zip(rows, rating_true, rating_est, strict=True):
            row.update({f"true_{k}": v for k, v in t.items()} | e)
    if out_dir is not None:
        entry["scatter_png"] = _scatter(
            truth, est, post_mean, Path(out_dir) / f"recovery_reps{r}.png", r, len(level_ids)
        )
    return entry


def _r_pair(rec: dict[str, Any]) -> dict[str, float | None]:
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
        note += f"; at {best['reps']} runs per level r(K) = {_fmt(rk)}, r(T) = {_fmt(rt)}"
    return {"reps": None, "met": False, "estimator": estimator, "note": note}


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _scatter(
    truth: np.ndarray,
    est: np.ndarray,
    post_mean: np.ndarray,
    path: Path,
    reps: int,
    n_levels: int,
) -> str:
    """True vs recovered per parameter: posterior means (filled) and best lattice points (open)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 4.3), constrained_layout=True)
    for j, (ax, name) in enumerate(zip(axes, ("K", "CCL threshold"), strict=True)):
        r_pm = _pearson(truth[:, j], post_mean[:, j])
        r_map = _pearson(truth[:, j], est[:, j])
        ax.scatter(
            truth[:, j],
            est[:, j],
            s=18,
            facecolors="none",
            edgecolors="0.55",
            lw=0.8,
            label=f"best lattice point, r = {_fmt(r_map)}",
        )
        ax.scatter(
            truth[:, j],
            post_mean[:, j],
            s=14,
            color="C0",
            alpha=0.85,
            label=f"posterior mean, r = {_fmt(r_pm)}",
        )
        ax.plot([0, 1], [0, 1], "k--", lw=0.8)
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(f"true {name}")
        ax.set_ylabel(f"recovered {name}")
        ax.set_title(name)
        ax.legend(loc="upper left", fontsize=8, frameon=False)
    fig.suptitle(f"Parameter recovery, {n_levels} levels x {reps} runs, n = {truth.shape[0]}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
