"""A whole participant session: checks, consent, practice, study levels, breaks, end.

Everything that can be wrong with the command (participant code, levels, database)
is checked before the window opens. The session row is created before the first
level with the counterbalancing cell, the level order and all run seeds, so a
session interrupted by a crash resumes at its first unfinished level with the same
order and the same disturbances.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pygame
from soclab.common.errors import BadInput
from soclab.common.signals import Terminated
from soclab.data.recorder import StorageFault
from soclab.experiment.agents import BotAgent, KeyboardAgent, ModelAgent
from soclab.experiment.app import App, AppConfig, QuitSession
from soclab.experiment.plan import level_order, participant_number, run_seed, validate_code
from soclab.experiment.study_plan import LEVEL_END, SessionPlan
from soclab.experiment.texts import ParticipantTexts
from soclab.levels.format import Level
from soclab.levels.registry import PAPER_LEVELS, PRACTICE_LEVEL, load_level

DEFAULT_MASTER_SEED = 2021


@dataclass
class PlayOptions:
    participant: str
    db: str | None = None
    pilot: bool = False
    levels: list[str] | None = None
    agent: str = "keyboard"
    practice: bool = True
    #: None: 1-7, or a study's own scale.
    scale: str | None = None
    probe_every: float | None = None
    break_seconds: float = 10.0
    #: None: DEFAULT_MASTER_SEED, or a study's own ``master_seed``.
    master_seed: int | None = None
    model_k: float = 0.5
    model_threshold: float = 0.5
    protocol: str | None = None
    screenshot_dir: str | None = None
    auto_screenshots: bool = False
    window_scale: float = 1.5
    #: A study file (or bundled study name) to run instead of the paper levels.
    study: str | None = None
    #: False: simulated participants play as fast as the machine allows (--fast).
    paced: bool = True


def _check_options(opts: PlayOptions) -> tuple[str, list[Level], Level | None, ParticipantTexts]:
    from soclab.experiment.session_options import check_play_options

    check_play_options(opts)  # declared types and ranges (one line, exit 2)
    code = validate_code(opts.participant)
    if opts.agent not in ("keyboard", "bot", "model"):
        raise BadInput(f"--agent {opts.agent!r}: expected keyboard, bot or model")
    if opts.scale not in (None, "1-7", "0-100"):
        raise BadInput(f"--scale {opts.scale!r}: expected 1-7 or 0-100")
    if not opts.paced and opts.agent == "keyboard":
        raise BadInput("--fast: only simulated participants (--agent bot or model) play unpaced")
    # Written so that NaN fails too (every comparison with NaN is false); the command
    # line already refuses it, this guards options built in code.
    if opts.probe_every is not None and not 0 < opts.probe_every < float("inf"):
        raise BadInput(f"--probe-every {opts.probe_every:g}: must be a finite number > 0 seconds")
    if not 0 <= opts.break_seconds < float("inf"):
        raise BadInput(f"--break-seconds {opts.break_seconds:g}: must be a finite number >= 0")
    if opts.study is not None:
        # The study's levels are built when the session is planned (experiment/study_plan.py).
        _check_study_options(opts)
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


def _check_study_options(opts: PlayOptions) -> None:
    """Options a study file decides itself may not be given with --study."""
    if opts.levels:
        raise BadInput("--levels: a study file names its own levels; give --study or --levels")
    if opts.probe_every is not None:
        raise BadInput(
            f"--probe-every {opts.probe_every:g}: a study file places its own probes "
            "(blocks.probes.every_s); leave --probe-every out with --study"
        )


def _level_files(levels) -> dict[str, str]:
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


def _agent(opts: PlayOptions, seed: int):
    if opts.agent == "bot":
        return BotAgent(seed)
    if opts.agent == "model":
        from soclab.model.params import ModelParams

        return ModelAgent(ModelParams.full(k=opts.model_k, threshold=opts.model_threshold), seed)
    return KeyboardAgent()


def _load_study(opts: PlayOptions):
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


def _master_seed(opts: PlayOptions, study_file) -> int:
    if opts.master_seed is not None:
        return opts.master_seed
    return DEFAULT_MASTER_SEED if study_file is None else study_file.spec.study.master_seed


def _model_params(opts: PlayOptions) -> dict | None:
    """The model's parameters, stored with a model session (None for other agents)."""
    if opts.agent != "model":
        return None
    from soclab.model.params import ModelParams

    return ModelParams.full(k=opts.model_k, threshold=opts.model_threshold).to_dict()


def _new_plan(
    opts: PlayOptions, code: str, session_no: int, study: list[Level], practice, study_file
) -> SessionPlan:
    """A fresh session: the paper levels in a Latin-square row, or a study's trials."""
    master = _master_seed(opts, study_file)
    if study_file is not None:
        from soclab.experiment.study_plan import new_study_plan

        return new_study_plan(study_file, code, session_no, master, practice)
    by_id = {lv.id: lv for lv in study}
    if practice is not None:
        by_id[practice.id] = practice
    cell, study_order = level_order([lv.id for lv in study], participant_number(code))
    order = ([practice.id] if practice is not None else []) + study_order
    seeds = [run_seed(master, code, session_no, i) for i in range(len(order))]
    config = {"seeds": seeds, "session_no": session_no, "level_files": _level_files(by_id.values())}
    return _plain_plan(order, seeds, by_id, cell, config)


def _plain_plan(order, seeds, by_id, cell, config) -> SessionPlan:
    """A session of whole levels, each ending with the level-end question."""
    n = len(order)
    return SessionPlan(order, seeds, by_id, cell, config, [LEVEL_END] * n, [{} for _ in order])


def _resumed_plan(opts, resume, config, study, practice, study_file) -> SessionPlan:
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
    return _plain_plan(order, seeds, by_id, resume.counterbalancing_cell, config)


def run_session(opts: PlayOptions) -> int:
    """Run (or resume) a session; returns 0 when completed, 3 when quit early.

    Quitting on any screen ends cleanly (3). A signal (``Terminated``) marks the open
    run and the session aborted and propagates, so the command exits 128 + signal
    with one line; the same command then resumes the session at that level.
    """
    from soclab.data.read import sessions
    from soclab.data.recorder import Recorder

    code, study, practice, texts = _check_options(opts)
    study_file = _load_study(opts)
    rec = Recorder(opts.db)  # an unreachable or bad database stops us here, before any window
    resume = rec.find_resumable(code)
    past = sessions(rec.engine)
    past = past[past["participant_code"] == code] if len(past) else past
    if resume is None and len(past) and (past["status"] == "completed").any():
        rec.close()
        raise BadInput(
            f"--participant {code}: this code already completed a session; use the next code"
        )
    try:
        if resume is not None:
            row = past[past["id"] == resume.session_id].iloc[0]
            plan = _resumed_plan(opts, resume, row["config"] or {}, study, practice, study_file)
        else:
            plan = _new_plan(opts, code, len(past), study, practice, study_file)
    except BadInput:
        rec.close()
        raise
    order, seeds, config = plan.order, plan.seeds, plan.config
    master = _master_seed(opts, study_file)
    scale = study_file.spec.study.scale if study_file is not None else (opts.scale or "1-7")

    agent = _agent(opts, seeds[0])
    cfg = AppConfig(
        pilot=opts.pilot,
        scale=scale,
        probe_every=opts.probe_every,
        break_seconds=opts.break_seconds,
        fullscreen=not opts.pilot,
        window_scale=opts.window_scale,
        screenshot_dir=Path(opts.screenshot_dir) if opts.screenshot_dir else None,
        auto_screenshots=opts.auto_screenshots,
        paced=opts.paced,
    )
    app = App(cfg, agent, rec, texts)
    title = "soclab" + (" - PILOT" if opts.pilot else "")
    display = app.open(title)
    # --agent bot is rehearsal data: its own participant kind, never counted as a person
    kind = {"model": "model", "bot": "bot"}.get(opts.agent, "human")
    state = _State()
    try:
        if resume is not None:
            rec.resume_session(resume.session_id)
            state.sid = sid = resume.session_id
            start_at = resume.next_order
            say(
                f"resuming session {sid} of {code} at {_where_in(order, start_at)} "
                f"({order[start_at]})"
            )
        else:
            consent = app.wait_keys(
                texts.lines("consent"),
                {pygame.K_y: "yes", pygame.K_n: "no"},
                title="Welcome",
                auto="yes",
                shot="consent",
            )
            if consent != "yes":
                return 3
            config.update(
                {
                    "app": {
                        k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()
                    },
                    "agent": opts.agent,
                    "protocol": texts.source,
                }
            )
            state.sid = sid = rec.start_session(
                participant_code=code,
                kind=kind,
                mode="pilot" if opts.pilot else "run",
                master_seed=master,
                config=config,
                counterbalancing_cell=plan.cell,
                level_order=order,
                display=display,
                model_params=_model_params(opts) if study_file is not None else None,
            )
            start_at = 0
            app.wait_keys(
                texts.lines("instructions"),
                {pygame.K_SPACE: "go"},
                title="Instructions",
                auto="go",
                shot="instructions",
            )
        return _play_levels(app, rec, state, plan, start_at, texts, cfg)
    except QuitSession as exc:
        # Any screen: consent (nothing recorded yet), instructions, a level, a break.
        _stop(app, rec, state, str(exc))
        return 0 if state.completed else 3
    except Terminated as exc:
        _stop(app, rec, state, f"signal {exc.name}")
        if not state.completed:
            exc.message = f"{summary_line(3, opts)} (stopped by {exc.name}; " + (
                "run and session marked aborted)" if state.sid is not None else "nothing recorded)"
            )
        raise
    except StorageFault as exc:  # the data is in a rescue file: say so on screen, then stop
        app.wait_keys(
            [
                "The data could not be saved to the database.",
                str(exc),
                "Please tell the experimenter.",
            ],
            {pygame.K_SPACE: "ok", pygame.K_ESCAPE: "ok"},
            title="Storage problem",
            auto="ok",
        )
        raise
    finally:
        rec.close()
        pygame.display.quit()


@dataclass
class _State:
    """Where a session is, so whatever stops it marks exactly what was open."""

    sid: int | None = None
    run_id: int | None = None
    completed: bool = False
    #: What the open run's summary gets besides the app's figures (a study trial's conditions).
    run_meta: dict = field(default_factory=dict)


def say(line: str) -> None:
    """A line for the experimenter's terminal (the participant sees the window)."""
    print(line, flush=True)


def _where_in(order: list[str], i: int) -> str:
    """ "practice" or "level N of M", numbering the study levels without the practice."""
    practice = 1 if order and order[0] == PRACTICE_LEVEL else 0
    if order[i] == PRACTICE_LEVEL:
        return "practice"
    return f"level {i + 1 - practice} of {len(order) - practice}"


def _stop(app: App, rec, state: _State, reason: str) -> None:
    """Mark the open run and the session aborted (buffers are flushed first by the recorder)."""
    if state.completed or state.sid is None:
        return
    app.log("session_quit", {"reason": reason}, time.perf_counter_ns())
    if state.run_id is not None:
        rec.end_run(state.run_id, status="aborted", summary=app.run_summary() | state.run_meta)
        state.run_id = None
    rec.end_session(state.sid, status="aborted")


def _play_levels(
    app: App,
    rec,
    state: _State,
    plan: SessionPlan,
    start_at: int,
    texts: ParticipantTexts,
    cfg: AppConfig,
) -> int:
    sid = state.sid
    order, seeds = plan.order, plan.seeds
    for i in range(start_at, len(order)):
        level = plan.levels[order[i]]
        if i > start_at:
            app.wait_keys(
                texts.lines("break"),
                {pygame.K_SPACE: "go"},
                title="Break",
                min_seconds=cfg.break_seconds,
                auto="go",
            )
        state.run_id = run_id = rec.start_run(
            sid, level_id=level.id, level_hash=level.content_hash, seed=seeds[i], order=i
        )
        state.run_meta = plan.meta[i]
        where = _where_in(order, i)
        name = _trial_label(level, plan.meta[i])
        say(f"{where} ({name}) started: run {run_id}")
        stats = app.play_level(level, run_id, seeds[i], where, end_probe=plan.end_probe[i])
        summary = stats.summary(app.refresh_hz) | plan.meta[i]
        rec.end_run(run_id, status="completed", summary=summary)
        state.run_id = None
        say(
            f"{where} ({name}) completed: {stats.crashes} crashes, "
            f"{stats.ticks / 60:.1f} s, {100 * summary['dropped_fraction']:.2f} % frames dropped"
        )
    rec.end_session(sid, status="completed")
    state.completed = True
    app.wait_keys(
        texts.lines("end"),
        {pygame.K_SPACE: "done", pygame.K_RETURN: "done", pygame.K_ESCAPE: "done"},
        title="Thank you",
        min_seconds=1.0,
        auto="done",
        shot="end",
    )
    return 0


def _trial_label(level: Level, meta: dict) -> str:
    """The level id, with a study trial's base level and conditions when it is one."""
    trial = meta.get("study", {})
    if "conditions" not in trial:
        return level.id
    cond = ", ".join(f"{k}={v}" for k, v in trial["conditions"].items())
    return f"trial {trial['trial']}: {trial['base_level']}" + (f", {cond}" if cond else "")


def summary_line(result: int, opts: PlayOptions) -> str:
    from soclab.data.db import display_url

    # Masked: the line is printed, and logs keep what a terminal shows.
    where = display_url(opts.db or os.environ.get("SOCLAB_DB") or "data/soclab.sqlite")
    return {
        0: f"session of {opts.participant} completed; recorded in {where}",
        3: f"session of {opts.participant} stopped early; data kept in {where}",
    }.get(result, "")
