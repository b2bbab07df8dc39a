"""Synthetic participants: a known parameter set played on real levels, for recovery
and the fit's tests (:mod:`analysis.recover`).

Their runs are simulated with their own seeds (:func:`participant_seeds`), never the
fit's common random numbers, and scored by the same statistics as a person's runs
(:mod:`analysis.fit.bank`), giving an :class:`~analysis.fit.bank.Observed` as a
participant's database rows would.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from soclab.analysis.fit.bank import Observed
from soclab.analysis.fit.run_stats import run_record, task_level


def participant_seeds(name: str, level_id: str, reps: int, seed: int) -> list[int]:
    """Run seeds of a synthetic participant: ``SeedSequence([seed, crc32(name), crc32(level), 7])``.

    They never coincide with a fit's CRN seeds (:func:`crn_seeds`), so a fit does not
    meet the very realisations that made the data.
    """
    ss = np.random.SeedSequence(
        [int(seed), zlib.crc32(name.encode()), zlib.crc32(level_id.encode()), 7]
    )
    return [int(x >> np.uint64(1)) for x in ss.generate_state(reps, np.uint64)]


def synthetic_batch(
    names: Sequence[str],
    params: Sequence[Any],
    level_ids: Sequence[str],
    reps: int,
    seed: int,
    runner: Any = None,
    level_texts: dict[str, str] | None = None,
) -> list[Observed]:
    """Counts of synthetic participants (``params``: ModelParams each) on ``reps`` runs per level.

    All participants of a level run as one batch (agents are batch-invariant, so
    this equals simulating each alone). Each Observed also holds its runs' probe
    judgement parts (``parts``), from which analysis/fit/ratings.py draws ratings.
    """
    texts = level_texts or {}
    tasks = []
    for lv in level_ids:
        seeds, plist = [], []
        for name, p in zip(names, params, strict=True):
            seeds += participant_seeds(name, lv, reps, seed)
            plist += [p] * reps
        tasks.append((lv, plist, seeds, texts.get(lv)))
    results = (
        runner.map(_synthetic_task, tasks)
        if runner is not None
        else [_synthetic_task(t) for t in tasks]
    )
    out = []
    for i, name in enumerate(names):
        sl = slice(i * reps, (i + 1) * reps)
        per = list(zip(level_ids, results, strict=True))
        out.append(
            Observed(
                participant=name,
                counts={lv: res[0][sl] for lv, res in per},
                drift={lv: res[1][sl] for lv, res in per},
                parts={lv: res[2][sl] for lv, res in per},
                level_texts={lv: texts[lv] for lv in level_ids if lv in texts},
            )
        )
    return out


def _synthetic_task(task: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from soclab.model.simulation import simulate

    lv, plist, seeds = task[:3]
    level = task_level(lv, task[3] if len(task) > 3 else None)
    return run_record(simulate(level, plist, seeds, record_frames=True), level)


def synthetic_observed(
    name: str, params: Any, level_ids: Sequence[str], reps: int, seed: int
) -> Observed:
    """One synthetic participant (see :func:`synthetic_batch`)."""
    return synthetic_batch([name], [params], level_ids, reps, seed)[0]


def study_participant(name: str, params: Any, study: str, code: str, seed: int) -> Observed:
    """A synthetic participant who plays one session of ``study`` as participant ``code``:
    each trial level as often as that session has it, with the trials' base levels."""
    from soclab.levels.study import expand, load_study

    runs: dict[str, int] = {}
    texts: dict[str, str] = {}
    bases: dict[str, str] = {}
    for t in expand(load_study(study), code):
        runs[t.level.id] = runs.get(t.level.id, 0) + 1
        texts[t.level.id] = t.level_toml()
        bases[t.level.id] = t.base_level
    parts: dict[str, Observed] = {}
    for n in sorted(set(runs.values())):
        ids = [lv for lv in runs if runs[lv] == n]
        one = synthetic_batch([name], [params], ids, n, seed, level_texts=texts)[0]
        parts |= dict.fromkeys(ids, one)
    return Observed(
        participant=name,
        counts={lv: parts[lv].counts[lv] for lv in runs},
        drift={lv: parts[lv].drift[lv] for lv in runs},
        parts={lv: parts[lv].parts[lv] for lv in runs},
        level_texts=texts,
        bases=bases,
    )
