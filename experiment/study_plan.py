"""A participant session planned from a study file (``soclab play --study FILE``).

:func:`levels.study.expand` turns the study into the participant's trials: level,
conditions, probes and run seed of each, in the study's order. This module makes a
session of them, the way experiment/session.py makes one of the paper levels:

* the run order is the trial order, after the practice level when there is one;
  each trial keeps the seed ``expand`` gives it (so ``soclab simulate --study``
  meets the same disturbances), and the practice gets the seed of the position
  after the last trial, which no trial of the session uses;
* the session config stores every trial (block, conditions, seed, level id and
  hash) and the text of every trial's level keyed by its id (``level_files``), so
  ``soclab replay`` rebuilds exactly the level a trial was played on and a resumed
  session plays the very trials it planned, even if the study file has changed;
* each run's summary gets its trial's description (:func:`run_meta`), so an
  analysis finds the conditions with the run (analysis/report/study.py).

A trial of a block with ``probes.after_trial`` ends with one question about the
whole trial (named :data:`levels.study.END_OF_TRIAL`), asked at the level end also
when the time limit cuts the trial off; the app asks no other level-end question
in a study session, so the probes are exactly those the study defines.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from typing import Any

from soclab.common.errors import BadInput
from soclab.common.seeding import run_seed
from soclab.levels.format import parse_level
from soclab.levels.level import Level
from soclab.levels.study import END_OF_TRIAL, Study, Trial, expand

#: The question of the level-end probe of ordinary sessions (experiment/app.py).
LEVEL_END = "level_end"


@dataclass
class SessionPlan:
    """What a session plays, by run order: level ids, seeds, levels, probes, run metadata."""

    order: list[str]
    seeds: list[int]
    levels: dict[str, Level]
    cell: int | None
    config: dict[str, Any]
    #: Per run order: the name of the probe asked at the level end (None: none).
    end_probe: list[str | None] = field(default_factory=list)
    #: Per run order: what goes into the run summary besides the app's figures.
    meta: list[dict[str, Any]] = field(default_factory=list)


def run_meta(study_id: str, trial: dict[str, Any]) -> dict[str, Any]:
    """The trial's description stored in its run summary under ``study``."""
    keys = ("trial", "block", "cell", "repetition", "base_level", "conditions", "after_trial")
    return {"study": {"id": study_id, **{k: trial[k] for k in keys}}}


def study_config(
    study: Study, code: str, session_no: int, master: int, trials: list[Trial], practice: str | None
) -> dict[str, Any]:
    """The session config of a study session: the study, every trial, every level's text.

    The same form for a participant in the app and for ``soclab simulate --study
    --db``, so one analysis reads both.
    """
    offset = 1 if practice is not None else 0
    described = [
        {
            "trial": t.index,
            "order": t.index + offset,
            "block": t.block,
            "block_index": t.block_index,
            "cell": t.cell,
            "repetition": t.repetition,
            "base_level": t.base_level,
            "level_id": t.level.id,
            "level_hash": t.level_hash,
            "conditions": dict(t.conditions),
            "seed": t.seed,
            "after_trial": t.after_trial,
        }
        for t in trials
    ]
    meta = study.spec.study
    return {
        "session_no": session_no,
        "level_files": {t.level.id: t.level_toml() for t in trials},
        "study": {
            "id": study.id,
            "title": meta.title,
            "version": meta.version,
            "source": study.source,
            "scale": meta.scale,
            "master_seed": master,
            "participant": code,
            "session": session_no,
            "practice": practice,
            "trials": described,
        },
    }


def new_study_plan(
    study: Study, code: str, session_no: int, master: int, practice: Level | None
) -> SessionPlan:
    """Plan a fresh session of ``study`` for participant ``code`` (session ``session_no``)."""
    trials = expand(study, code, session=session_no, master=master)
    config = study_config(
        study, code, session_no, master, trials, practice.id if practice is not None else None
    )
    plan = _plan(config, master, code)
    config["seeds"] = plan.seeds
    if practice is not None:
        plan.levels[practice.id] = practice
    return plan


def resumed_study_plan(
    config: dict[str, Any], study: Study, practice: Level | None, where: str
) -> SessionPlan:
    """The plan a study session stored when it started (its trials, levels and seeds)."""
    stored = config.get("study")
    if not isinstance(stored, dict) or "trials" not in stored:
        raise BadInput(f"{where}: it is not a study session; resume it without --study")
    if stored.get("id") != study.id:
        raise BadInput(
            f"{where}: it is a session of study {stored.get('id')!r}, not of {study.id!r} "
            f"({study.source}); resume it with --study {stored.get('source')}"
        )
    plan = _plan(config, int(stored["master_seed"]), str(stored["participant"]))
    if plan.seeds != list(config.get("seeds", [])):
        raise BadInput(f"{where}: its stored run seeds disagree with its stored trials")
    if stored.get("practice") is not None:
        from soclab.levels.registry import load_level

        lv = practice if practice is not None else load_level(str(stored["practice"]))
        plan.levels[lv.id] = lv
    return plan


def _plan(config: dict[str, Any], master: int, code: str) -> SessionPlan:
    """Order, seeds, levels, end probes and run metadata from a study session's config."""
    stored = config["study"]
    trials = stored["trials"]
    files = config.get("level_files") or {}
    levels: dict[str, Level] = {}
    for t in trials:
        lid = t["level_id"]
        if lid not in levels:
            levels[lid] = _stored_level(files, lid, t["level_hash"])
    order = [t["level_id"] for t in trials]
    seeds = [int(t["seed"]) for t in trials]
    end_probe: list[str | None] = [END_OF_TRIAL if t["after_trial"] else None for t in trials]
    meta = [run_meta(stored["id"], t) for t in trials]
    if stored.get("practice") is not None:
        order.insert(0, str(stored["practice"]))
        # The position after the last trial: a seed no trial of the session has.
        seeds.insert(0, run_seed(master, code, int(stored["session"]), len(trials)))
        end_probe.insert(0, LEVEL_END)
        meta.insert(0, {"study": {"id": stored["id"], "practice": True}})
    return SessionPlan(order, seeds, levels, None, config, end_probe, meta)


def _stored_level(files: dict[str, str], level_id: str, level_hash: str) -> Level:
    """A trial's level from the text stored with the session; its content hash must match."""
    where = f"the level text of {level_id!r} stored with the session"
    try:
        level = parse_level(tomllib.loads(files[level_id]), where)
    except (KeyError, TypeError, tomllib.TOMLDecodeError) as exc:
        raise BadInput(
            f"{where} is missing or not TOML ({exc}): the database was altered"
        ) from None
    if level.content_hash != level_hash:
        raise BadInput(f"{where} has hash {level.content_hash}, the trial {level_hash}")
    return level
