"""Several variants of one level in one simulation batch: the fit's study trials.

A study's trials of one base level (the factorial study's drift on/off × input noise
none/weak/strong) differ only in what the engine applies, drift and input noise; the
model sees the same geometry, speeds, view and probes on each. A simulation's cost
per tick is mostly the model's per-tick work, paid once per batch whatever its size,
so the trials' runs are simulated in one batch: one engine per trial
(:class:`EngineGroup`, each stepping its own ships exactly as alone) and one model
batch over all their ships. An agent's trajectory does not depend on its batch
(docs/design.md §9), so every run is the run it is when its trial is simulated alone.
"""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Sequence
from typing import Any

import numpy as np
from soclab.levels.engine import Engine
from soclab.levels.observation import Observation, StepResult

#: Level fields that only the engine reads (and a level's name): variants that differ
#: in these alone share a model batch.
ENGINE_ONLY = ("id", "drift", "input_noise")

_OBS_SHARED = ("tick", "rows_dy")
_STEP_SHARED = ("tick", "t")


def group_key(level: Any) -> str:
    """What the model sees of ``level``: equal for variants that may share a batch."""
    canon = level.canonical()
    return repr({k: v for k, v in canon.items() if k not in ENGINE_ONLY})


class EngineGroup:
    """The engines of several levels (one per level, ``sizes[i]`` ships each) as one batch.

    Has what :class:`soclab.model.run_loop.LevelRun` and
    :func:`soclab.model.simulation.simulate` use of an engine (``reset``, ``step``,
    ``observe``, ``crashes``); ship ``j`` of level ``i`` is ship ``sum(sizes[:i]) + j``.
    The levels must have one :func:`group_key` (the same time limit, rows and obstacles).
    """

    def __init__(self, levels: Sequence[Any], sizes: Sequence[int]) -> None:
        if len({group_key(lv) for lv in levels}) != 1:
            raise ValueError("an engine group needs levels that differ only in drift and noise")
        self.engines = [Engine(lv, n_ships=int(n)) for lv, n in zip(levels, sizes, strict=True)]
        self.edges = np.cumsum([0, *sizes])
        self.n = int(self.edges[-1])

    @property
    def crashes(self) -> np.ndarray:
        return np.concatenate([e.crashes for e in self.engines])

    def reset(self, seeds: Sequence[Any]) -> Observation:
        seeds = list(seeds)
        e = self.edges
        return _join(
            Observation,
            [eng.reset(seeds[e[i] : e[i + 1]]) for i, eng in enumerate(self.engines)],
            _OBS_SHARED,
        )

    def step(self, u: np.ndarray) -> StepResult:
        u = np.asarray(u, dtype=np.int64)
        e = self.edges
        parts = [eng.step(u[e[i] : e[i + 1]]) for i, eng in enumerate(self.engines)]
        return _join(StepResult, parts, _STEP_SHARED)

    def observe(self) -> Observation:
        return _join(Observation, [eng.observe() for eng in self.engines], _OBS_SHARED)


def _join(cls: Any, parts: list[Any], shared: tuple[str, ...]) -> Any:
    """One ``cls`` (an Observation or StepResult) from per-engine parts, ship axis first;
    the ``shared`` fields (equal in every part) are the first part's."""
    if len(parts) == 1:
        return parts[0]
    names, getter = _FIELDS[cls]
    cols = zip(names, zip(*map(getter, parts), strict=True), strict=True)
    return cls(*[col[0] if k in shared else np.concatenate(col) for k, col in cols])


def _fields(cls: Any) -> tuple[tuple[str, ...], Any]:
    names = tuple(f.name for f in dataclasses.fields(cls) if f.init)
    return names, operator.attrgetter(*names)


#: per joined class: its fields in order and one getter of them all
_FIELDS = {cls: _fields(cls) for cls in (Observation, StepResult)}


def simulate_group_task(task: list[tuple]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Several levels' simulation tasks, each ``(level_id, points, seeds[, level_text])``
    (a study trial's level, stored with its session), of one :func:`group_key` in one
    batch. Per task: M points × R seeds → (M, R, len(STATS)) counts, (M, R) drift and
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
    engine = EngineGroup(levels, sizes) if len(task) > 1 else None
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

    The levels of one group (``group_of``: base level and :func:`group_key`) share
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
