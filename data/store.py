"""The synchronous writes of the recorder: sessions, runs and fits, one statement set each.

These happen between levels (a session's start and end, a run's start and end, a
fit), so they run on the caller's thread inside one write transaction that the
:class:`~data.recorder.Recorder` opens. Each function validates what a user can get
wrong (``BadInput``) and builds rows with the schema's types (docs/design.md §6).
"""

from __future__ import annotations

import os
import re
import uuid
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from soclab.common.errors import BadInput
from soclab.data.columns import opt_float, text
from soclab.data.db import describe_error
from soclab.data.integrity import store_digest
from soclab.data.jsonutil import refuse_nul
from soclab.data.provenance import config_hash as hash_config
from soclab.data.provenance import git_commit, software_version
from soclab.data.schema import (
    PARTICIPANT_CODE_PATTERN,
    PARTICIPANT_KINDS,
    SESSION_MODES,
    Event,
    Fit,
    Participant,
    Run,
    Session,
    utcnow,
)
from sqlalchemy import Connection, insert, select, update
from sqlalchemy.exc import IntegrityError

_CODE_RE = re.compile(PARTICIPANT_CODE_PATTERN)
_SEED_MAX = 2**63


def validate_participant_code(code: str) -> str:
    """Return ``code`` if it is a valid pseudonym (2–32 of A–Z a–z 0–9 _ -), else ``BadInput``."""
    if not isinstance(code, str) or not _CODE_RE.fullmatch(code):  # "$" allows a final \n
        raise BadInput(
            f"participant code {code!r} is invalid: use 2-32 letters, digits, '_' or '-' "
            "(a pseudonym, never a name)"
        )
    return code


def seed_value(value: Any, what: str) -> int:
    """A seed that fits a signed 64-bit column, else ``BadInput``."""
    try:
        seed = int(value)
    except (TypeError, ValueError):
        raise BadInput(f"{what} {value!r} is not an integer") from None
    if not 0 <= seed < _SEED_MAX:
        raise BadInput(f"{what} {seed} is outside [0, 2**63)")
    return seed


def _opt_int(d: Mapping[str, Any] | None, key: str) -> int | None:
    if not d or d.get(key) is None:
        return None
    return int(d[key])


# -------------------------------------------------------------------------- sessions
def session_row(
    *,
    kind: str,
    mode: str,
    master_seed: int,
    config: Mapping[str, Any] | None,
    counterbalancing_cell: int | None,
    level_order: Sequence[str],
    display: Mapping[str, Any] | None,
    model_params: Mapping[str, Any] | None,
    summaries_only: bool,
    station: str,
) -> dict[str, Any]:
    """A new session row with its provenance, after checking kind and mode."""
    if kind not in PARTICIPANT_KINDS:
        raise BadInput(f"participant kind {kind!r} is not one of {', '.join(PARTICIPANT_KINDS)}")
    if mode not in SESSION_MODES:
        raise BadInput(f"session mode {mode!r} is not one of {', '.join(SESSION_MODES)}")
    if kind != "model" and (mode == "sim" or summaries_only or model_params):
        raise BadInput(
            f"a {kind} session cannot be mode 'sim', summaries_only or carry model_params"
        )
    disp = dict(display) if display else None
    cfg = dict(config) if config is not None else {}
    for what, value in (
        ("session config", cfg),
        ("level order", list(level_order)),
        ("display", disp),
        ("model parameters", model_params),
    ):
        refuse_nul(value, what)
    now = utcnow()
    return {
        "uuid": str(uuid.uuid4()),
        "mode": mode,
        "status": "running",
        "started_at": now,
        "heartbeat_at": now,
        "station": station,
        "pid": os.getpid(),
        "software_version": software_version(),
        "git_commit": git_commit(),
        "config_hash": hash_config(cfg),
        "config": cfg,
        "master_seed": seed_value(master_seed, "master seed"),
        "counterbalancing_cell": None
        if counterbalancing_cell is None
        else int(counterbalancing_cell),
        "level_order": [str(level) for level in level_order],
        "display_width": _opt_int(disp, "width"),
        "display_height": _opt_int(disp, "height"),
        "refresh_hz": opt_float(disp.get("refresh_hz")) if disp else None,
        "display": disp,
        "model_params": dict(model_params) if model_params is not None else None,
        "summaries_only": bool(summaries_only),
    }


def participant_id(conn: Connection, code: str, kind: str) -> int:
    """The participant's id, creating it; ``BadInput`` if the code has another kind."""
    found = conn.execute(
        select(Participant.id, Participant.kind).where(Participant.code == code)
    ).first()
    if found is None:
        try:
            with conn.begin_nested():
                return conn.execute(
                    insert(Participant).values(code=code, kind=kind).returning(Participant.id)
                ).scalar_one()
        except IntegrityError:  # created by another station meanwhile
            found = conn.execute(
                select(Participant.id, Participant.kind).where(Participant.code == code)
            ).one()
    if found.kind != kind:
        raise BadInput(f"participant code {code!r} is already used by a {found.kind}")
    return found.id


def refuse_parallel_session(conn: Connection, pid: int, code: str) -> None:
    """A person sits one session at a time: ``BadInput`` if one is running."""
    live = conn.execute(
        select(Session.id, Session.station).where(
            Session.participant_id == pid, Session.status == "running"
        )
    ).first()
    if live is not None:
        raise BadInput(
            f"participant {code!r} already has a running session {live.id} "
            f"on station {live.station!r}"
        )


def finish_session(
    conn: Connection,
    session_id: int,
    status: str,
    *,
    reason: str | None = None,
    run_ends: Mapping[int, Mapping[str, Any]] | None = None,
) -> None:
    """End a session: its open runs are aborted (with their frame counts), digest stored."""
    now = utcnow()
    for rid, values in (run_ends or {}).items():
        conn.execute(
            update(Run)
            .where(Run.id == rid, Run.status == "running")
            .values(status="aborted", ended_at=now, **values)
        )
    conn.execute(
        update(Run)
        .where(Run.session_id == session_id, Run.status == "running")
        .values(status="aborted", ended_at=now)
    )
    conn.execute(
        update(Session)
        .where(Session.id == session_id)
        .values(status=status, ended_at=now, heartbeat_at=now)
    )
    if reason:
        conn.execute(
            insert(Event).values(
                session_id=session_id, kind="session_aborted", payload={"reason": reason}
            )
        )
    store_digest(conn, session_id)


# ------------------------------------------------------------------------------ runs
def insert_run(
    conn: Connection, session_id: int, level_id: str, level_hash: str, seed: int, order: int
) -> int:
    """A new attempt at ``order``; a repeated order must keep the first level and seed."""
    prior = conn.execute(
        select(Run.attempt, Run.level_id, Run.seed)
        .where(Run.session_id == session_id, Run.order == order)
        .order_by(Run.attempt)
    ).all()
    if prior and (prior[0].level_id != level_id or prior[0].seed != seed):
        raise BadInput(
            f"run order {order} of session {session_id} was first played as level "
            f"{prior[0].level_id!r} with seed {prior[0].seed}; a new attempt must keep both"
        )
    attempt = prior[-1].attempt + 1 if prior else 0
    return conn.execute(
        insert(Run)
        .values(
            session_id=session_id,
            level_id=level_id,
            level_hash=level_hash,
            seed=seed,
            order=order,
            attempt=attempt,
            status="running",
            started_at=utcnow(),
        )
        .returning(Run.id)
    ).scalar_one()


def insert_runs(
    conn: Connection, session_id: int, runs: Iterable[Mapping[str, Any]], status: str
) -> list[int]:
    """Finished runs of a bulk simulation in one statement; returns their ids."""
    now = utcnow()
    rows = [
        {
            "session_id": session_id,
            "level_id": text(spec["level_id"], "level id", 64),
            "level_hash": text(spec["level_hash"], "level hash", 64),
            "seed": seed_value(spec["seed"], "run seed"),
            "order": int(spec["order"]),
            "attempt": int(spec.get("attempt", 0)),
            "status": status,
            "started_at": spec.get("started_at", now),
            "ended_at": spec.get("ended_at", now),
            "summary": dict(spec.get("summary") or {}),
        }
        for spec in runs
    ]
    if not rows:
        return []
    try:
        result = conn.execute(insert(Run).returning(Run.id, sort_by_parameter_order=True), rows)
    except IntegrityError as exc:
        raise BadInput(
            f"session {session_id}: duplicate (order, attempt) in add_runs: {describe_error(exc)}"
        ) from None
    return [r[0] for r in result]


# ------------------------------------------------------------------------------ fits
def insert_fit(
    conn: Connection,
    where: str,
    participant_code: str,
    model_variant: str,
    method: str,
    params: Mapping[str, Any],
    uncertainty: Mapping[str, Any] | None = None,
    objective: float | None = None,
    loglik: float | None = None,
    aic: float | None = None,
    bic: float | None = None,
    n_simulations: int | None = None,
    run_ids: Sequence[int] | None = None,
    config: Mapping[str, Any] | None = None,
) -> int:
    """A per-participant fit (docs/design.md §7) for an existing participant; its id."""
    code = validate_participant_code(participant_code)
    pid = conn.execute(select(Participant.id).where(Participant.code == code)).scalar_one_or_none()
    if pid is None:
        raise BadInput(f"participant {code!r} does not exist in {where}")
    return conn.execute(
        insert(Fit)
        .values(
            participant_id=pid,
            model_variant=text(model_variant, "model variant", 32),
            method=text(method, "fit method", 64),
            params=dict(params),
            uncertainty=dict(uncertainty) if uncertainty is not None else None,
            objective=opt_float(objective),
            loglik=opt_float(loglik),
            aic=opt_float(aic),
            bic=opt_float(bic),
            n_simulations=None if n_simulations is None else int(n_simulations),
            run_ids=[int(r) for r in run_ids] if run_ids is not None else None,
            config_hash=hash_config(dict(config)) if config is not None else None,
            software_version=software_version(),
            created_at=utcnow(),
        )
        .returning(Fit.id)
    ).scalar_one()
