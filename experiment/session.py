"""A whole participant session: checks, consent, practice, study levels, breaks, end.

Everything that can be wrong with the command (participant code, levels, database)
is checked before the window opens. The session row is created before the first
level with the counterbalancing cell, the level order and all run seeds, so a
session interrupted by a crash resumes at its first unfinished level with the same
order and the same disturbances.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pygame
from soclab.common import pipes
from soclab.common.clock import TICK_HZ
from soclab.common.errors import BadInput
from soclab.common.signals import Terminated
from soclab.data.faults import StorageFault
from soclab.experiment import session_time
from soclab.experiment.app import App
from soclab.experiment.display import AppConfig
from soclab.experiment.screens import QuitSession
from soclab.experiment.session_setup import (
    PlayOptions,
    check_options,
    master_seed_of,
    model_params_of,
    new_plan,
    resumed_plan,
    session_agent,
    study_file_of,
)
from soclab.experiment.study_plan import SessionPlan
from soclab.experiment.texts import ParticipantTexts
from soclab.levels.engine import warm_up
from soclab.levels.level import Level
from soclab.levels.registry import PRACTICE_LEVEL


def run_session(opts: PlayOptions) -> int:
    """Run (or resume) a session; returns 0 when completed, 3 when quit early.

    Quitting on any screen ends cleanly (3). A signal (``Terminated``) marks the open
    run and the session aborted and propagates, so the command exits 128 + signal
    with one line; the same command then resumes the session at that level.
    """
    from soclab.data.database import as_database
    from soclab.data.read import sessions
    from soclab.data.recorder import Recorder

    code, study, practice, texts = check_options(opts)
    study_file = study_file_of(opts)
    # An unreachable or bad database stops us here, before any window; so does one
    # nobody chose that does not exist yet (no second pilot database by accident).
    rec = Recorder(as_database(opts.db, write=True, create_implicit=False))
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
            plan = resumed_plan(opts, resume, row["config"] or {}, study, practice, study_file)
        else:
            plan = new_plan(opts, code, len(past), study, practice, study_file)
    except BadInput:
        rec.close()
        raise
    order, seeds, config = plan.order, plan.seeds, plan.config
    master = master_seed_of(opts, study_file)
    scale = study_file.spec.study.scale if study_file is not None else (opts.scale or "1-7")

    study_breaks = study_file.spec.study.breaks if study_file is not None else None
    before = session_time.breaks(plan, opts.break_seconds, study_breaks, paced=opts.paced)
    start = resume.next_order if resume is not None else 0
    took = session_time.estimate(
        plan,
        before,
        opts.probe_every,
        start=start,
        person=opts.agent == "keyboard",
        paced=opts.paced,
    )
    say(f"{'remaining' if resume is not None else 'session'} of {code}: {took.line()}")

    agent = session_agent(opts, seeds[0])
    cfg = AppConfig(
        pilot=opts.pilot,
        scale=scale,
        probe_every=opts.probe_every,
        break_seconds=(
            session_time.DEFAULT_BREAK_S if opts.break_seconds is None else opts.break_seconds
        ),
        fullscreen=not opts.pilot,
        window_scale=opts.window_scale,
        screenshot_dir=Path(opts.screenshot_dir) if opts.screenshot_dir else None,
        auto_screenshots=opts.auto_screenshots,
        paced=opts.paced,
    )
    app = App(cfg, agent, rec, texts)
    warm_up(plan.levels[order[0]])  # the kernels' one-time load, before any screen or run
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
                    "breaks_s": before,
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
                model_params=model_params_of(opts) if study_file is not None else None,
            )
            start_at = 0
            app.wait_keys(
                texts.lines("instructions"),
                {pygame.K_SPACE: "go"},
                title="Instructions",
                footer=f"This session takes about {took.minutes()} minutes.",
                auto="go",
                shot="instructions",
            )
        return _play_levels(app, rec, state, plan, start_at, texts, before)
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
    """A line for the experimenter's terminal (the participant sees the window).

    A terminal piped into a reader that has gone (``| head``) loses the lines, not the
    session.
    """
    pipes.say(line)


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
    before: list[float],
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
                min_seconds=before[i],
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
        timing = (
            f", {100 * summary['dropped_fraction']:.2f} % frames dropped" if stats.paced else ""
        )
        say(
            f"{where} ({name}) completed: {stats.crashes} crashes, {stats.ticks / TICK_HZ:.1f} s{timing}"
        )
    rec.end_session(sid, status="completed")
    state.completed = True
    app.wait_keys(
        texts.lines("end"),
        {pygame.K_SPACE: "done", pygame.K_RETURN: "done", pygame.K_ESCAPE: "done"},
        title="Thank you",
        min_seconds=1.0 if app.cfg.paced else 0.0,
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
    from soclab.data.database import Database, locate
    from soclab.data.db import display_url

    # Masked: the line is printed, and logs keep what a terminal shows.
    db = opts.db
    where = db.display_url if isinstance(db, Database) else display_url(locate(db).url)
    return {
        0: f"session of {opts.participant} completed; recorded in {where}",
        3: f"session of {opts.participant} stopped early; data kept in {where}",
    }.get(result, "")
