"""The paper's simulation study (Kahl et al. 2021, §4): 10 conditions × 6 levels × N seeds,
once noise-free and once with the model's default noise, and with or without the CCL
mechanisms of the authors' code.

Conditions (docs/design.md §4.4): the baseline (SCL only, dynamic K) and the full model
with fixed K ∈ {0.3, 0.5, 0.7} × CCL threshold ∈ {0.3, 0.5, 0.7}. Each of the six paper
levels runs as one batch of ``10 × N`` agents through :func:`model.simulation.simulate`
(agents of a batch may differ in variant, K and threshold; a trajectory does not
depend on its batch), and the batches run in parallel processes.

**Noise settings.** ``"off"`` runs every setup as ``ModelParams.without_noise()``
(whatever random elements of the model that switch turns off; the report lists
them), ``"on"`` with the default noise (model/NOTES.md, "Sensorimotor noise"). The
study runs both by default (:data:`NOISE_CHOICES`), and every claim is ruled on
under each; every row of the grid carries its setting in the ``noise`` column. Both
settings meet the same run seeds, so the disturbances of level c are the same draws
in both.

**CCL settings.** ``"compas"`` (the default) runs the model's defaults, with the CCL
mechanisms the authors' code has and the paper does not describe (the selection
boost, the depletion penalty and the explanation of low SoC; model/NOTES.md items
22–24); ``"paper"`` runs every setup as ``ModelParams.without_compas_ccl()``. Each
(noise, CCL) pair is one setting of the report (``constants.setting_key``), with the
same run seeds.

**Seeds.** Run seed = ``SeedSequence(master, spawn_key=(level index, seed index))``
as a 63-bit integer. Every condition meets the *same* seeds on a level (common
random numbers), so conditions can be compared run by run (paired tests), and the
same master seed gives identical results whatever the number of workers.

**Measures** per run are the shared ones of :mod:`analysis.measures` — the very
functions that score participants — applied to the model's per-tick input and its
LL/HL SoC traces: crashes, strategy changes (onsets of held direction changes in
the input, at the measure's default 10 ms steps, the authors' simulation step, and at
50 ms steps, one ACT-R cycle), mean LL and HL SoC, LL/HL
SoC over 150 ms before and 600 ms after each change. The CCL's own strategy
*selections* are kept as well, and the SoC over the same windows around the
selections that action monitoring triggered (model-internal; a person has none).

Pipeline (:func:`run_paper`): grid → database (:mod:`analysis.paper.record`) →
figures (:mod:`analysis.paper.figures`) → tables (:mod:`analysis.paper.tables`) and
claim tests (:mod:`analysis.paper.stats`) per noise setting → ``report.md``,
``cells.csv``, ``k_effect.csv`` and ``runs.csv`` (:mod:`analysis.paper.report`).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from soclab.analysis.measures import (
    ACTR_STEP_S,
    finite_mean,
    mean_soc_around_changes,
    soc_around_monitor_selections,
    strategy_changes_batch,
)
from soclab.analysis.paper.conditions import (
    Condition,
    Example,
    ccl_settings,
    noise_settings,
    run_seed,
    study_conditions,
)
from soclab.analysis.paper.constants import (
    DEFAULT_SEEDS,
    EXAMPLES,
    MEASURES,
    setting_key,
)
from soclab.common.clock import DT
from soclab.common.errors import BadInput
from soclab.common.seeding import DEFAULT_MASTER_SEED
from soclab.model.params import ModelParams

if TYPE_CHECKING:
    from soclab.data.database import Database


# ----------------------------------------------------------------- per-run work
def measure_runs(result: Any) -> dict[str, np.ndarray]:
    """The shared measures of every run of a ``simulate(..., record_internals=True)`` result."""
    tr = result.traces
    if tr is None:
        raise ValueError("measure_runs needs simulate(..., record_internals=True)")
    lengths = np.asarray(result.ticks, dtype=np.int64)
    n = lengths.size
    times = strategy_changes_batch(tr["input"].T, lengths=lengths, t0=DT)
    times50 = strategy_changes_batch(tr["input"].T, step_s=ACTR_STEP_S, lengths=lengths, t0=DT)
    ticks_all = np.arange(1, tr["input"].shape[0] + 1)
    t_all = ticks_all * DT
    out = {name: np.full(n, np.nan) for name in MEASURES}
    out["crashes"] = np.asarray(result.crashes, dtype=float)
    out["strategy_changes"] = np.array([tc.size for tc in times], dtype=float)
    out["strategy_changes_50ms"] = np.array([tc.size for tc in times50], dtype=float)
    out["strategy_selections"] = np.asarray(result.strategy_selections, dtype=float)
    out["mean_ll_soc"] = np.asarray(result.mean_ll_soc, dtype=float)
    out["mean_hl_soc"] = np.asarray(result.mean_hl_soc, dtype=float)
    for i in range(n):
        m = int(lengths[i])
        t = t_all[:m]
        events = result.events[i]
        for name in ("ll", "hl"):
            soc = tr[f"{name}_soc"][:m, i]
            for suffix, tc in (("", times[i]), ("_50ms", times50[i])):
                before, after = mean_soc_around_changes(t, soc, tc)
                out[f"{name}_soc_before{suffix}"][i] = before
                out[f"{name}_soc_after{suffix}"][i] = after
            before, after = soc_around_monitor_selections(ticks_all[:m], soc, events, DT)
            out[f"{name}_soc_before_monitor"][i] = finite_mean(before)
            out[f"{name}_soc_after_monitor"][i] = finite_mean(after)
        out["monitor_selections"][i] = float(before.size)
    out["ticks"] = lengths.astype(float)
    return out


@dataclass
class Task:
    """One batch: all conditions × some seed indices of one level."""

    level_index: int
    level_id: str
    seed_indices: list[int]
    master_seed: int
    conditions: list[Condition]


def run_task(task: Task) -> pd.DataFrame:
    """Simulate one batch and return one row per run with its measures (runs in a worker)."""
    from soclab.levels.registry import load_level
    from soclab.model.simulation import simulate

    level = load_level(task.level_id)
    seeds = [run_seed(task.master_seed, task.level_index, s) for s in task.seed_indices]
    params, run_seeds, rows = [], [], []
    for ci, cond in enumerate(task.conditions):
        for si, seed in zip(task.seed_indices, seeds, strict=True):
            params.append(cond.params)
            run_seeds.append(seed)
            p = cond.params
            rows.append(
                {
                    "noise": cond.noise,
                    "ccl": cond.ccl,
                    "condition": cond.name,
                    "condition_index": ci,
                    "variant": p.variant,
                    "k": np.nan if p.k is None else p.k,
                    "threshold": np.nan if p.threshold is None else p.threshold,
                    "level_id": level.id,
                    "level_index": task.level_index,
                    "level_hash": level.content_hash,
                    "seed_index": si,
                    "seed": seed,
                }
            )
    result = simulate(level, params, run_seeds, record_internals=True)
    df = pd.DataFrame(rows)
    for name, values in measure_runs(result).items():
        df[name] = values
    df["strategies"] = [" ".join(s["strategy"] for s in sel) for sel in result.selections]
    return df


def make_tasks(
    n_seeds: int, master_seed: int, workers: int, conditions: list[Condition], levels: list[str]
) -> list[Task]:
    """Split the grid into setting × level × seed-chunk batches, enough to keep every
    worker busy. A batch holds one (noise, CCL) setting: the noise and CCL parameters are
    structural (shared by all agents of a ``simulate`` call). ``condition_index`` counts
    within a setting.
    """
    groups: dict[str, list[Condition]] = {}
    for cond in conditions:
        groups.setdefault(cond.setting, []).append(cond)
    n_batches = len(levels) * len(groups)
    chunks = max(1, min(n_seeds, math.ceil(2 * workers / n_batches))) if workers > 1 else 1
    tasks = []
    for group in groups.values():
        for li, lid in enumerate(levels):
            for part in np.array_split(np.arange(n_seeds), chunks):
                if part.size:
                    tasks.append(Task(li, lid, [int(s) for s in part], master_seed, group))
    return tasks


def run_grid(
    n_seeds: int = DEFAULT_SEEDS,
    *,
    master_seed: int = DEFAULT_MASTER_SEED,
    workers: int | None = None,
    conditions: list[Condition] | None = None,
    levels: list[str] | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Every run of the grid with its measures, sorted by setting (in the order the
    conditions give), condition, level and seed.

    ``workers`` processes (default: the machine's cores); 1 runs in this process.
    A tqdm bar on stderr counts finished runs when ``progress``.
    """
    from soclab.common.progress import bar as progress_bar
    from soclab.levels.registry import PAPER_LEVELS

    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise BadInput(f"paper: --seeds must be a whole number >= 1, got {n_seeds!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BadInput(f"paper: --workers must be a whole number >= 1, got {workers!r}")
    conditions = conditions or study_conditions()
    levels = list(levels or PAPER_LEVELS)
    tasks = make_tasks(n_seeds, master_seed, workers, conditions, levels)
    total = len(levels) * len(conditions) * n_seeds
    parts: list[pd.DataFrame] = []
    bar = progress_bar(progress, total=total, unit="run", desc="paper grid")
    try:
        if workers == 1 or len(tasks) == 1:
            for task in tasks:
                parts.append(run_task(task))
                bar.update(len(task.seed_indices) * len(task.conditions))
        else:
            # longest levels first, so the last batch does not run alone
            order = sorted(tasks, key=lambda t: -len(t.seed_indices))
            with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
                futures = {pool.submit(run_task, t): t for t in order}
                for fut in as_completed(futures):
                    parts.append(fut.result())
                    t = futures[fut]
                    bar.update(len(t.seed_indices) * len(t.conditions))
    finally:
        bar.close()
    runs = pd.concat(parts, ignore_index=True)
    order = {n: i for i, n in enumerate(dict.fromkeys(c.setting for c in conditions))}
    runs["_order"] = [
        order[setting_key(n, c)] for n, c in zip(runs["noise"], runs["ccl"], strict=True)
    ]
    keys = ["_order", "condition_index", "level_index", "seed_index"]
    return runs.sort_values(keys).drop(columns="_order").reset_index(drop=True)


# ------------------------------------------------------------------ examples
def simulate_examples(
    master_seed: int = DEFAULT_MASTER_SEED,
    examples: Sequence[tuple] = EXAMPLES,
    *,
    noise: bool = True,
    ccl: str = "compas",
) -> list[Example]:
    """Re-simulate the example runs with frames and internals (bit-identical to the grid's)."""
    from soclab.levels.registry import PAPER_LEVELS, load_level
    from soclab.model.simulation import simulate

    out = []
    for panel, level_id, k, thr, seed_index in examples:
        level = load_level(level_id)
        params = ModelParams.full(k=k, threshold=thr)
        params = params if noise else params.without_noise()
        params = params if ccl == "compas" else params.without_compas_ccl()
        seed = run_seed(master_seed, PAPER_LEVELS.index(level.id), seed_index)
        res = simulate(level, params, [seed], record_internals=True, record_frames=True)
        n = int(res.ticks[0])
        times = strategy_changes_batch(res.traces["input"][:n, 0][None, :], t0=DT)[0]
        out.append(
            Example(
                panel, level.id, f"K={k:g} T={thr:g}", params, seed, res, level, None, times,
                "on" if noise else "off", ccl,
            )
        )  # fmt: skip
    return out


# ----------------------------------------------------------------- orchestrate
def run_paper(
    n_seeds: int = DEFAULT_SEEDS,
    out: str | Path = "paper-out",
    *,
    workers: int | None = None,
    db: Database | str | None = None,
    master_seed: int = DEFAULT_MASTER_SEED,
    progress: bool = True,
    record: bool = True,
    log: Callable[[str], None] | None = None,
    noise: str = "both",
    ccl: str = "compas",
) -> dict[str, Any]:
    """The whole study: grid, database, figures, tables, claim tests and ``report.md``.

    ``noise`` is a key of :data:`NOISE_CHOICES`: ``"both"`` (default) runs the grid
    noise-free and with the default noise and rules on every claim under each.
    ``db``: where the grid is recorded (None: the simulations' database).
    ``ccl`` is a key of :data:`CCL_CHOICES`: ``"compas"`` (default) the model's
    defaults, ``"paper"`` ``ModelParams.without_compas_ccl()``, ``"both"`` both.
    Returns a JSON-ready summary (timings, paths, verdicts per setting).
    """
    from soclab.analysis.paper import bases as paper_bases
    from soclab.analysis.paper import figures as paper_figures
    from soclab.analysis.paper import record as paper_record
    from soclab.analysis.paper import report as paper_report
    from soclab.analysis.paper import tables as paper_tables

    noises = noise_settings(noise)
    ccls = ccl_settings(ccl)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"paper: --out {str(out)!r} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"paper: cannot create --out {str(out)!r}: {exc.strerror}") from None
    say = log or (lambda _msg: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    conditions = study_conditions(noises, ccls)
    settings = list(dict.fromkeys(c.setting for c in conditions))
    parts = {c.setting: (c.noise, c.ccl) for c in conditions}
    runs = run_grid(
        n_seeds, master_seed=master_seed, workers=workers, conditions=conditions, progress=progress
    )
    timings["grid_s"] = time.perf_counter() - t0
    say(f"grid: {len(runs)} runs in {timings['grid_s']:.1f} s")
    t1 = time.perf_counter()
    examples = {
        s: simulate_examples(master_seed, noise=parts[s][0] == "on", ccl=parts[s][1])
        for s in settings
    }
    timings["examples_s"] = time.perf_counter() - t1
    stored: dict[str, Any] = {}
    if record:
        t1 = time.perf_counter()
        all_examples = [e for s in settings for e in examples[s]]
        stored = paper_record.record_grid(
            db, runs, conditions, master_seed=master_seed, examples=all_examples
        )
        timings["record_s"] = time.perf_counter() - t1
        say(f"recorded in {stored['db']} in {timings['record_s']:.1f} s")
    t1 = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}
    for s in settings:
        n, c = parts[s]
        sub = runs[(runs["noise"] == n) & (runs["ccl"] == c)].reset_index(drop=True)
        results[s] = {
            "runs": sub,
            "cells": paper_tables.cell_table(sub),
            "k_effect": paper_tables.k_effect_table(sub),
            "claims": paper_bases.evaluate_all(sub),
            "examples": examples[s],
        }
    timings["stats_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    for s in settings:
        r = results[s]
        n, c = parts[s]
        r["figures"] = paper_figures.write_figures(r["runs"], r["examples"], out, noise=n, ccl=c)
    timings["figures_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t0
    meta = {
        "n_seeds": n_seeds,
        "master_seed": master_seed,
        "workers": workers or os.cpu_count() or 1,
        "n_runs": len(runs),
        "noise": list(noises),
        "ccl": list(ccls),
        "settings": list(settings),
        "timings": {k: round(v, 2) for k, v in timings.items()},
        "database": stored,
    }
    paths = paper_report.write_report(out, runs, results, meta)
    timings["total_s"] = time.perf_counter() - t0
    meta["timings"]["total_s"] = round(timings["total_s"], 2)
    keep = ("id", "key", "basis", "claim", "verdict", "summary")
    return {
        **meta,
        "out": str(out),
        "files": {k: str(v) for k, v in paths.items()},
        "claims": {s: [{k: c[k] for k in keep} for c in results[s]["claims"]] for s in settings},
    }
