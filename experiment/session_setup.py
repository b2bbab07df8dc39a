"""A participant session before the window opens: its options (:class:`PlayOptions`),
their checks, the agent, the study file, the master seed and the session plan (a new
one, or the stored one of a session that resumes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from soclab.common.errors import BadInput
from soclab.common.seeding import (
    DEFAULT_MASTER_SEED,
    participant_number,
    run_seed,
    validate_code,
)
from soclab.experiment.agents import BotAgent, KeyboardAgent, ModelAgent
from soclab.experiment.plan import level_order
from soclab.experiment.study_plan import LEVEL_END, SessionPlan
from soclab.experiment.texts import ParticipantTexts
from soclab.levels.level import Level
from soclab.levels.registry import PAPER_LEVELS, PRACTICE_LEVEL, load_level
from soclab.model.params import ModelParams

if TYPE_CHECKING:
    from soclab.data.database import Database


@dataclass
class PlayOptions:
    participant: str
    #: The participants' database (opened by the command), or its URL; None: located.
    db: Database | str | None = None
    pilot: bool = False
    levels: list[str] | None = None
    agent: str = "keyboard"
    practice: bool = True
    #: None: 1-7, or a study's own scale.
    scale: str | None = None
    probe_every: float | None = None
    #: None: the study's own breaks, else 10 s (experiment/session_time.py).
    break_seconds: float | None = None
    #: None: DEFAULT_MASTER_SEED, or a study's own ``master_seed``.
    master_seed: int | None = None
    #: The model of ``--agent model`` (``--k``, ``--threshold``, ``--baseline``; None: 0.5).
    model_k: float | None = None
    model_threshold: float | None = None
    model_baseline: bool = False
    protocol: str | None = None
    screenshot_dir: str | None = None
    auto_screenshots: bool = False
    window_scale: float = 1.5
    #: A study file (or bundled study name) to run instead of the paper levels.
    study: str | None = None
    #: False: simulated participants play as fast as the machine allows (--fast).
    paced: bool = True


def check_options(opts: PlayOptions) -> tuple[str, list[Level], Level | None, ParticipantTexts]:
    from soclab.experiment.session_options import check_play_options

    check_play_options(opts)  # declared types and ranges (one line, exit 2)
    code = validate_code(opts.participant)
    if opts.agent not in ("keyboard", "bot", "model"):
        raise BadInput(f"--agent {opts.agent!r}: expected keyboard, bot or model")
    if opts.scale not in (None, "1-7", "0-100"):
        raise BadInput(f"--scale {opts.scale!r}: expected 1-7 or 0-100")
    given = opts.model_k is not None or opts.model_threshold is not None or opts.model_baseline
    if given and opts.agent != "model":
        raise BadInput("--k, --threshold and --baseline set the model of --agent model only")
    if opts.agent == "model":
        model_params(opts)  # --baseline with --k or --threshold is one line, before any work
    if not opts.paced and opts.agent == "keyboard":
        raise BadInput("--fast: only simulated participants (--agent bot or model) play unpaced")
    # Written so that NaN fails too (every comparison with NaN is false); the command
    # line already refuses it, this guards options built in code.
    if opts.probe_every is not None and not 0 < opts.probe_every < float("inf"):
        raise BadInput(f"--probe-every {opts.probe_every:g}: must be a finite number > 0 seconds")
    if opts.break_seconds is not None and not 0 <= opts.break_seconds < float("inf"):
        raise BadInput(f"--break-seconds {opts.break_seconds:g}: must be a finite number >= 0")
    if opts.study is not None:
        # The study's levels are built when the session is planned (experiment/study_plan.py).
        check_study_options(opts)
        study: list[Level] = []
        practice = load_level(PRACTICE_LEVEL) if opts.practice else None
        return code, study, practice, ParticipantTexts.load(opts.protocol)
    names = opts.levels or list(PAPER_LEVELS)
    study = [load_level(n) for n in names]
    ids = [lv.id for lv in study]
    if len(set(ids)) != len(ids):
        raise BadInput(f"--levels {','.join(names)}: a level appears twice")
    practice = load_level(PRACTICE_LEVEL) if opts.practice else None
    texts = ParticipantTexts.load(opts.protocol)
    return code, study, practice, texts


def check_study_options(opts: PlayOptions) -> None:
    """Options a study file decides itself may not be given with --study."""
    if opts.levels:
        raise BadInput("--levels: a study file names its own levels; give --study or --levels")
    if opts.probe_every is not None:
        raise BadInput(
            f"--probe-every {opts.probe_every:g}: a study file places its own probes "
            "(blocks.probes.every_s); leave --probe-every out with --study"
        )


def level_files(levels) -> dict[str, str]:
    """The text of every level played from a file (not bundled), keyed by level id.

    Stored with the session, so a replay can rebuild exactly that level (its content
    hash is checked) even when the file has moved or changed since.
    """
    from soclab.levels.registry import BUNDLED_DIR

    out = {}
    for lv in levels:
        path = Path(lv.source)
        if lv.source and path.is_file() and path.resolve().parent != BUNDLED_DIR:
            out[lv.id] = path.read_text(encoding="utf-8")
    return out


def model_params(opts: PlayOptions) -> ModelParams:
    """The parameters of the model that plays with ``--agent model``."""
    from soclab.model.params_input import params_from_options

    return params_from_options(opts.model_k, opts.model_threshold, opts.model_baseline)


def session_agent(opts: PlayOptions, seed: int):
    if opts.agent == "bot":
        return BotAgent(seed)
    if opts.agent == "model":
        return ModelAgent(model_params(opts), seed)
    return KeyboardAgent()


def study_file_of(opts: PlayOptions):
    """The study file of ``--study`` (validated), or None."""
    if opts.study is None:
        return None
    from soclab.levels.study import load_study

    study = load_study(opts.study)
    if opts.scale is not None and opts.scale != study.spec.study.scale:
        raise BadInput(
            f"--scale {opts.scale}: study {study.id} asks on its own scale "
            f"{study.spec.study.scale} ([study] scale in {study.source}); leave --scale out"
        )
    return study


def master_seed_of(opts: PlayOptions, study_file) -> int:
    if opts.master_seed is not None:
        return opts.master_seed
    return DEFAULT_MASTER_SEED if study_file is None else study_file.spec.study.master_seed


def model_params_of(opts: PlayOptions) -> dict | None:
    """The model's parameters, stored with a model session (None for other agents)."""
    if opts.agent != "model":
        return None
    return model_params(opts).to_dict()


def new_plan(
    opts: PlayOptions, code: str, session_no: int, study: list[Level], practice, study_file
) -> SessionPlan:
    """A fresh session: the paper levels in a Latin-square row, or a study's trials."""
    master = master_seed_of(opts, study_file)
    if study_file is not None:
        from soclab.experiment.study_plan import new_study_plan

        return new_study_plan(study_file, code, session_no, master, practice)
    by_id = {lv.id: lv for lv in study}
    if practice is not None:
        by_id[practice.id] = practice
    cell, study_order = level_order([lv.id for lv in study], participant_number(code))
    order = ([practice.id] if practice is not None else []) + study_order
    seeds = [run_seed(master, code, session_no, i) for i in range(len(order))]
    config = {"seeds": seeds, "session_no": session_no, "level_files": level_files(by_id.values())}
    return plain_plan(order, seeds, by_id, cell, config)


def plain_plan(order, seeds, by_id, cell, config) -> SessionPlan:
    """A session of whole levels, each ending with the level-end question."""
    n = len(order)
    return SessionPlan(order, seeds, by_id, cell, config, [LEVEL_END] * n, [{} for _ in order])


def resumed_plan(opts, resume, config, study, practice, study_file) -> SessionPlan:
    """The stored plan of an interrupted session: its order, seeds and levels."""
    where = f"session {resume.session_id} of {resume.participant_code}"
    if study_file is not None:
        from soclab.experiment.study_plan import resumed_study_plan

        plan = resumed_study_plan(config, study_file, practice, where)
        if plan.order != list(resume.level_order):
            raise BadInput(f"{where}: its level order disagrees with its stored trials")
        plan.cell = resume.counterbalancing_cell
        return plan
    if isinstance(config.get("study"), dict):
        stored = config["study"]
        raise BadInput(
            f"{where} is a session of study {stored.get('id')!r}; resume it with "
            f"--study {stored.get('source')}"
        )
    by_id = {lv.id: lv for lv in study}
    if practice is not None:
        by_id[practice.id] = practice
    order, seeds = list(resume.level_order), list(config.get("seeds", []))
    for lv in [lv for lv in order if lv not in by_id]:
        by_id[lv] = load_level(lv)
    if len(seeds) != len(order):
        raise BadInput(f"{where}: its stored config has no run seeds; cannot resume")
    return plain_plan(order, seeds, by_id, resume.counterbalancing_cell, config)
