"""Several variants of one level in one simulation batch: the fit's study trials.

A study's trials of one base level (the factorial study's drift on/off × input noise
none/weak/strong) differ only in what the engine applies, drift and input noise; the
model sees the same geometry, speeds, view and probes on each. A simulation's cost
per tick is mostly the model's per-tick work, paid once per batch whatever its size,
so the trials' runs are simulated in one batch: one engine stepping the ships of all
the trials (:meth:`Engine.of_variants`, every ship exactly as alone) and one model
batch over all of them. An agent's trajectory does not depend on its batch
(docs/design.md §9), so every run is the run it is when its trial is simulated alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from soclab.levels.engine import Engine


def simulate_group_task(task: list[tuple]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Several levels' simulation tasks, each ``(level_id, points, seeds[, level_text])``
    (a study trial's level, stored with its session), of one
    :func:`~soclab.levels.variants.variant_key` in one batch. Per task: M points × R seeds → (M, R, len(STATS)) counts, (M, R) drift and
    (M, R, Q, 2) probe parts (:func:`task_stats`), the same whatever the batch (runs do
    not depend on it). ``None`` as a point is the baseline. A module-level function, so
    that it can be shipped to worker processes and Dask workers."""
    from soclab.analysis.fit.run_stats import task_level
    from soclab.model.simulation import simulate

    levels = [task_level(t[0], t[3] if len(t) > 3 else None) for t in task]
    params, seeds, sizes = [], [], []
    for t in task:
        pp, ss = batch_params(t[1], t[2])
        params += pp
        seeds += ss
        sizes.append(len(ss))
    engine = Engine.of_variants(levels, sizes) if len(task) > 1 else None
    res = simulate(levels[0], params, seeds, record_frames=True, engine=engine)
    edges = np.cumsum([0, *sizes])
    out = []
    for i, (t, level) in enumerate(zip(task, levels, strict=True)):
        part = _Runs(res, slice(edges[i], edges[i + 1])) if engine is not None else res
        out.append(task_stats(part, level, len(t[1]), len(t[2])))
    return out


def batch_params(points: Sequence[Any], seeds: Sequence[int]) -> tuple[list, list]:
    """The (params, seeds) of a task's runs: each point with every seed, point-major.
    ``None`` as a point is the baseline."""
    from soclab.model.params import ModelParams

    params = []
    for p in points:
        pp = (
            ModelParams.baseline()
            if p is None
            else ModelParams.full(k=float(p[0]), threshold=float(p[1]))
        )
        params.extend([pp] * len(seeds))
    return params, list(seeds) * len(points)


def task_stats(res: Any, level: Any, m: int, r: int) -> tuple[np.ndarray, ...]:
    """A task's (M, R, S) counts, (M, R) drift and (M, R, Q, 2) probe parts from its runs
    (the drift excursion and the judgements whatever ``--stats`` says, so one bank
    serves every choice)."""
    from soclab.analysis.fit.run_stats import STATS, run_record

    st, dr, parts = run_record(res, level)
    return (
        st.reshape(m, r, len(STATS)),
        dr.reshape(m, r),
        parts.reshape(m, r, *parts.shape[1:]),
    )


class _Runs:
    """The runs ``rows`` of a simulation result: what :func:`task_stats` reads of one."""

    def __init__(self, res: Any, rows: slice) -> None:
        self.crashes = res.crashes[rows]
        self.ticks = res.ticks[rows]
        self.probes = res.probes[rows]
        self.frames = {k: v[:, rows] for k, v in res.frames.items()}


def plan_tasks(
    missing: dict[str, list[Any]], group_of: dict[str, Any], level_reps: dict[str, int], runs: int
) -> list[list[tuple[str, list[Any]]]]:
    """The simulation tasks of a bank's missing points: per task, (level, points) items.

    The levels of one group (``group_of``: base level and :func:`~soclab.levels.variants.variant_key`) share
    tasks; a group's runs (points × the level's runs) are split into as few tasks of
    at most ``runs`` runs as cover them, each task taking an equal share of every
    level's points (no small remainder batch: a batch's cost per run falls with its
    size). A group of one level is split as that level alone.
    """
    groups: dict[Any, list[str]] = {}
    for lv, pts in missing.items():
        if pts:
            groups.setdefault(group_of[lv], []).append(lv)
    tasks = []
    for members in groups.values():
        total = sum(len(missing[lv]) * level_reps[lv] for lv in members)
        n_tasks = max(1, -(-total // max(1, runs)))
        n_tasks = min(n_tasks, max(len(missing[lv]) for lv in members))
        sizes = {lv: -(-len(missing[lv]) // n_tasks) for lv in members}
        for k in range(n_tasks):
            items = [
                (lv, missing[lv][k * sizes[lv] : (k + 1) * sizes[lv]])
                for lv in members
                if missing[lv][k * sizes[lv] : (k + 1) * sizes[lv]]
            ]
            if items:
                tasks.append(items)
    return tasks
