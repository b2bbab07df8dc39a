"""Parameter and model recovery on the real protocol (docs/design.md §7).

Synthetic participants are simulated by the model with known parameters and pushed
through the same fitting pipeline as real participants (:func:`analysis.fit.optimise.fit_observed`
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
  (:mod:`analysis.recover.ratings`).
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
from soclab.analysis.fit.bank import BASELINE, SimBank, allocate_reps
from soclab.analysis.fit.optimise import FitSettings, fit_observed
from soclab.analysis.fit.synthetic import synthetic_batch
from soclab.analysis.recover.stats import (
    ESTIMATORS,
    across_replications,
    format_r,
    lowest_r_entries,
    pearson_r,
    r_pair,
    recommend,
    recovery_stats,
)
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
    store: Any = None,
) -> dict[str, Any]:
    """Simulate, fit and summarise; see the module docstring. Returns a JSON-ready dict.

    With ``replications`` > 1 the whole recovery is repeated with new participants
    (design seed ``seed + i``) and new CRN seeds (fit seed ``settings.seed + i``);
    ``by_reps`` holds the first replication in full, ``across_replications`` the
    spread of r over all of them, and the recommendation is sized by the lowest r.
    ``progress``: tqdm bars on stderr for the simulation tasks and the fits.
    ``store``: the bank store (:class:`analysis.fit.bank_store.BankStore`) the CRN
    simulations are read from and written to, the one ``soclab fit`` uses (``None``:
    in memory, for this call only).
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
    bases: dict[str, str] = {}
    if study is not None:
        from soclab.analysis.recover.ratings import study_levels

        if level_ids:
            raise BadInput("recover: give --levels or --study, not both")
        level_ids, texts, bases = study_levels(study)
    level_ids = list(level_ids or PAPER_LEVELS)
    # every synthetic participant plays each level equally often, whatever ``reps``, so
    # one allotment (and one bank) serves every protocol size, as a fit of the study's
    # participants allots it
    level_reps = allocate_reps(dict.fromkeys(level_ids, 1), bases, s.sim_reps)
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
    n_simulated = n_points = n_read = 0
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
            bank = SimBank(
                level_ids,
                s_i.sim_reps,
                s_i.seed,
                runner,
                level_texts=texts,
                store=store,
                level_reps=level_reps,
                bases=bases,
            )
            try:
                if precompute:
                    bank.precompute_lattice()
                    bank.save()
                out_i = out_dir if i == 0 else None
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
                        out_i,
                        fitted,
                        texts,
                    )  # fmt: skip
                    for r in reps
                ]
            finally:
                bank.save()
            if i == 0:
                doc["by_reps"] = by_reps
            doc["replication_runs"].append(
                {
                    "fit_seed": s_i.seed,
                    "design_seed": seed + i,
                    "by_reps": [
                        {"reps": e["reps"]} | {key: r_pair(e[key]) for key in ESTIMATORS.values()}
                        for e in by_reps
                    ],
                }
            )
            n_simulated += bank.n_simulated_runs
            n_points += len(bank)
            n_read += bank.n_loaded_points
        doc["backend"] = runner.backend
    doc["n_simulated_runs"] = n_simulated
    doc["lattice_points_simulated"] = n_points
    doc["bank"] = {
        "dir": str(store.root) if store is not None and store.root is not None else None,
        "level_points_read": n_read,
        "runs_per_candidate": int(sum(level_reps.values())),
    }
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
    from soclab.analysis.recover import ratings as rr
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
        r_pm = pearson_r(truth[:, j], post_mean[:, j])
        r_map = pearson_r(truth[:, j], est[:, j])
        ax.scatter(
            truth[:, j],
            est[:, j],
            s=18,
            facecolors="none",
            edgecolors="0.55",
            lw=0.8,
            label=f"best lattice point, r = {format_r(r_map)}",
        )
        ax.scatter(
            truth[:, j],
            post_mean[:, j],
            s=14,
            color="C0",
            alpha=0.85,
            label=f"posterior mean, r = {format_r(r_pm)}",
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
