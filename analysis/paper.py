"""The paper's simulation study (Kahl et al. 2021, §4): 10 conditions × 6 levels × N seeds.

Conditions (SPEC §4.4): the baseline (SCL only, dynamic K) and the full model with
fixed K ∈ {0.3, 0.5, 0.7} × CCL threshold ∈ {0.3, 0.5, 0.7}. Each of the six paper
levels runs as one batch of ``10 × N`` agents through :func:`model.agent.simulate`
(agents of a batch may differ in variant, K and threshold; a trajectory does not
depend on its batch), and the batches run in parallel processes.

**Seeds.** Run seed = ``SeedSequence(master, spawn_key=(level index, seed index))``
as a 63-bit integer. Every condition meets the *same* seeds on a level (common
random numbers), so conditions can be compared run by run (paired tests), and the
same master seed gives identical results whatever the number of workers.

**Measures** per run are the shared ones of :mod:`analysis.measures` — the very
functions that score participants — applied to the model's per-tick input and its
LL/HL SoC traces: crashes, strategy changes (onsets of held direction changes in
the input), mean LL and HL SoC, LL/HL SoC over 150 ms before and 600 ms after each
change. The CCL's own strategy *selections* are kept as well (model-internal; a
person has none).

Pipeline (:func:`run_paper`): grid → database (a summaries-only model session per
condition, plus full frames/model frames of the example runs) → figures
(:mod:`analysis.paper_figures`) → claim tests (:mod:`analysis.paper_stats`) →
``report.md`` and ``cells.csv`` (:mod:`analysis.paper_report`).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from soclab.analysis.measures import DT, mean_soc_around_changes, strategy_changes_batch
from soclab.common.errors import BadInput
from soclab.model.params import ModelParams

#: Master seed of the study unless ``--seed`` says otherwise.
DEFAULT_MASTER_SEED = 2021
DEFAULT_SEEDS = 20
KS = (0.3, 0.5, 0.7)
THRESHOLDS = (0.3, 0.5, 0.7)
#: The examples of the dynamics figure: (panel, level id, K, threshold, seed index).
EXAMPLES = (
    ("a", "a_cone_marked_light", 0.5, 0.7, 0),
    ("b", "e_unmarked_medium_short", 0.5, 0.7, 0),
)

#: Per-run measure columns, in report order.
MEASURES = (
    "crashes",
    "strategy_changes",
    "strategy_selections",
    "mean_ll_soc",
    "mean_hl_soc",
    "ll_soc_before",
    "ll_soc_after",
    "hl_soc_before",
    "hl_soc_after",
)


@dataclass(frozen=True)
class Condition:
    """One model setup of the grid: a name for tables and figures, and its parameters."""

    name: str
    params: ModelParams

    @property
    def is_baseline(self) -> bool:
        return not self.params.uses_ccl


def paper_conditions(
    ks: Sequence[float] = KS, thresholds: Sequence[float] = THRESHOLDS, *, noise: bool = True
) -> list[Condition]:
    """Baseline first, then K × threshold with K varying slowest (the paper's 10 setups).

    ``noise=False`` runs every setup without the model's sensorimotor noise
    (model/NOTES.md, "Sensorimotor noise"), for a sensitivity comparison.
    """

    def setup(params: ModelParams) -> ModelParams:
        return params if noise else params.without_noise()

    out = [Condition("baseline", setup(ModelParams.baseline()))]
    for k in ks:
        for t in thresholds:
            out.append(Condition(f"K={k:g} T={t:g}", setup(ModelParams.full(k=k, threshold=t))))
    return out


def run_seed(master: int, level_index: int, seed_index: int) -> int:
    """The run seed of (level, seed index): a 63-bit int from SeedSequence(master, key)."""
    ss = np.random.SeedSequence(int(master), spawn_key=(int(level_index), int(seed_index)))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


# ----------------------------------------------------------------- per-run work
def measure_runs(result: Any) -> dict[str, np.ndarray]:
    """The shared measures of every run of a ``simulate(..., record_internals=True)`` result."""
    tr = result.traces
    if tr is None:
        raise ValueError("measure_runs needs simulate(..., record_internals=True)")
    lengths = np.asarray(result.ticks, dtype=np.int64)
    n = lengths.size
    times = strategy_changes_batch(tr["input"].T, lengths=lengths, t0=DT)
    t_all = np.arange(1, tr["input"].shape[0] + 1) * DT
    out = {name: np.full(n, np.nan) for name in MEASURES}
    out["crashes"] = np.asarray(result.crashes, dtype=float)
    out["strategy_changes"] = np.array([tc.size for tc in times], dtype=float)
    out["strategy_selections"] = np.asarray(result.strategy_selections, dtype=float)
    out["mean_ll_soc"] = np.asarray(result.mean_ll_soc, dtype=float)
    out["mean_hl_soc"] = np.asarray(result.mean_hl_soc, dtype=float)
    for i in range(n):
        m = int(lengths[i])
        t = t_all[:m]
        for name in ("ll", "hl"):
            before, after = mean_soc_around_changes(t, tr[f"{name}_soc"][:m, i], times[i])
            out[f"{name}_soc_before"][i] = before
            out[f"{name}_soc_after"][i] = after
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
    from soclab.model.agent import simulate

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
    """Split the grid into level × seed-chunk batches: enough to keep every worker busy."""
    chunks = max(1, min(n_seeds, math.ceil(2 * workers / len(levels)))) if workers > 1 else 1
    tasks = []
    for li, lid in enumerate(levels):
        for part in np.array_split(np.arange(n_seeds), chunks):
            if part.size:
                tasks.append(Task(li, lid, [int(s) for s in part], master_seed, conditions))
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
    """Every run of the grid with its measures, sorted by condition, level and seed.

    ``workers`` processes (default: the machine's cores); 1 runs in this process.
    A tqdm bar on stderr counts finished runs when ``progress``.
    """
    from soclab.levels.registry import PAPER_LEVELS
    from tqdm import tqdm

    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise BadInput(f"paper: --seeds must be a whole number >= 1, got {n_seeds!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BadInput(f"paper: --workers must be a whole number >= 1, got {workers!r}")
    conditions = conditions or paper_conditions()
    levels = list(levels or PAPER_LEVELS)
    tasks = make_tasks(n_seeds, master_seed, workers, conditions, levels)
    total = len(levels) * len(conditions) * n_seeds
    parts: list[pd.DataFrame] = []
    bar = tqdm(total=total, unit="run", desc="paper grid", disable=not progress, leave=False)
    try:
        if workers == 1 or len(tasks) == 1:
            for task in tasks:
                parts.append(run_task(task))
                bar.update(len(task.seed_indices) * len(conditions))
        else:
            # longest levels first, so the last batch does not run alone
            order = sorted(tasks, key=lambda t: -len(t.seed_indices))
            with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
                futures = {pool.submit(run_task, t): t for t in order}
                for fut in as_completed(futures):
                    parts.append(fut.result())
                    bar.update(len(futures[fut].seed_indices) * len(conditions))
    finally:
        bar.close()
    runs = pd.concat(parts, ignore_index=True)
    return runs.sort_values(["condition_index", "level_index", "seed_index"]).reset_index(drop=True)


# ------------------------------------------------------------------ examples
@dataclass
class Example:
    """A fully traced run for the dynamics figure (re-simulated alone: same seed, same run)."""

    panel: str
    level_id: str
    condition: str
    params: ModelParams
    seed: int
    result: Any
    level: Any
    run_id: int | None = None
    change_times: np.ndarray = field(default_factory=lambda: np.zeros(0))


def simulate_examples(
    master_seed: int = DEFAULT_MASTER_SEED,
    examples: Sequence[tuple] = EXAMPLES,
    *,
    noise: bool = True,
) -> list[Example]:
    """Re-simulate the example runs with frames and internals (bit-identical to the grid's)."""
    from soclab.levels.registry import PAPER_LEVELS, load_level
    from soclab.model.agent import simulate

    out = []
    for panel, level_id, k, thr, seed_index in examples:
        level = load_level(level_id)
        params = ModelParams.full(k=k, threshold=thr)
        params = params if noise else params.without_noise()
        seed = run_seed(master_seed, PAPER_LEVELS.index(level.id), seed_index)
        res = simulate(level, params, [seed], record_internals=True, record_frames=True)
        n = int(res.ticks[0])
        times = strategy_changes_batch(res.traces["input"][:n, 0][None, :], t0=DT)[0]
        out.append(
            Example(panel, level.id, f"K={k:g} T={thr:g}", params, seed, res, level, None, times)
        )
    return out


# ------------------------------------------------------------------ database
def _summary(row: pd.Series) -> dict[str, Any]:
    out: dict[str, Any] = {"study": "paper", "condition": row["condition"]}
    out["seed_index"] = int(row["seed_index"])
    for name in (*MEASURES, "ticks"):
        v = float(row[name])
        out[name] = None if math.isnan(v) else (int(v) if name in _COUNTS else v)
    out["strategies"] = row["strategies"].split() if row["strategies"] else []
    return out


_COUNTS = {"crashes", "strategy_changes", "strategy_selections", "ticks"}


def record_grid(
    db: str | None,
    runs: pd.DataFrame,
    conditions: list[Condition],
    *,
    master_seed: int,
    examples: Sequence[Example] = (),
) -> dict[str, Any]:
    """Store the grid: a summaries-only model session per condition (``add_runs``), and
    the example runs in full (frames, model frames, events) via ``analysis.simstore``.

    Returns the database (display form), session ids per condition and example run ids.
    """
    from soclab.analysis.simstore import participant_code, record_simulation
    from soclab.data.recorder import Recorder

    config = {
        "study": "paper",
        "seeds": int(runs["seed_index"].nunique()),
        "levels": sorted(runs["level_id"].unique().tolist()),
    }
    sessions: dict[str, int] = {}
    with Recorder(db) as rec:
        where = rec.where
        for cond in conditions:
            sub = runs[runs["condition"] == cond.name]
            sid = rec.start_session(
                participant_code=participant_code(cond.params),
                kind="model",
                mode="sim",
                master_seed=int(master_seed),
                config=dict(config, condition=cond.name),
                model_params=cond.params.to_dict(),
                summaries_only=True,
            )
            specs = [
                {
                    "level_id": r["level_id"],
                    "level_hash": r["level_hash"],
                    "seed": int(r["seed"]),
                    "order": i,
                    "summary": _summary(r),
                }
                for i, (_, r) in enumerate(sub.iterrows())
            ]
            rec.add_runs(sid, specs)
            rec.end_session(sid, status="completed")
            sessions[cond.name] = sid
        for ex in examples:
            (rid,) = record_simulation(
                rec,
                ex.level,
                ex.result,
                master_seed=master_seed,
                config={"study": "paper-example", "panel": ex.panel},
            )
            ex.run_id = rid
    return {
        "db": where,
        "sessions": sessions,
        "example_run_ids": {ex.panel: ex.run_id for ex in examples},
    }


# ----------------------------------------------------------------- orchestrate
def run_paper(
    n_seeds: int = DEFAULT_SEEDS,
    out: str | Path = "paper-out",
    *,
    workers: int | None = None,
    db: str | None = None,
    master_seed: int = DEFAULT_MASTER_SEED,
    progress: bool = True,
    record: bool = True,
    log: Callable[[str], None] | None = None,
    noise: bool = True,
) -> dict[str, Any]:
    """The whole study: grid, database, figures, claim tests, ``report.md`` and ``cells.csv``.

    Returns a JSON-ready summary (timings, paths, verdicts).
    """
    from soclab.analysis import paper_figures, paper_report, paper_stats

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
    conditions = paper_conditions(noise=noise)
    runs = run_grid(
        n_seeds, master_seed=master_seed, workers=workers, conditions=conditions, progress=progress
    )
    timings["grid_s"] = time.perf_counter() - t0
    say(f"grid: {len(runs)} runs in {timings['grid_s']:.1f} s")
    t1 = time.perf_counter()
    examples = simulate_examples(master_seed, noise=noise)
    timings["examples_s"] = time.perf_counter() - t1
    stored: dict[str, Any] = {}
    if record:
        t1 = time.perf_counter()
        stored = record_grid(db, runs, conditions, master_seed=master_seed, examples=examples)
        timings["record_s"] = time.perf_counter() - t1
        say(f"recorded in {stored['db']} in {timings['record_s']:.1f} s")
    t1 = time.perf_counter()
    cells = paper_stats.cell_table(runs)
    claims = paper_stats.evaluate_claims(runs)
    timings["stats_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    figures = paper_figures.write_figures(runs, examples, out)
    timings["figures_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t0
    meta = {
        "n_seeds": n_seeds,
        "master_seed": master_seed,
        "workers": workers or os.cpu_count() or 1,
        "n_runs": len(runs),
        "noise": noise,
        "timings": {k: round(v, 2) for k, v in timings.items()},
        "database": stored,
    }
    paths = paper_report.write_report(out, runs, cells, claims, figures, examples, meta)
    timings["total_s"] = time.perf_counter() - t0
    meta["timings"]["total_s"] = round(timings["total_s"], 2)
    return {
        **meta,
        "out": str(out),
        "files": {k: str(v) for k, v in paths.items()},
        "claims": [{k: c[k] for k in ("id", "claim", "verdict", "summary")} for c in claims],
    }
