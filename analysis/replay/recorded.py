"""A recorded run as the replay reads it: its frames, inputs, model frames and probes from
the database (:func:`load_run`), and its level with the content hash checked
(:func:`resolve_level`); docs/design.md §7.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from soclab.common.errors import BadInput
from soclab.data.columns import (
    frame_arrays,
)
from soclab.levels.format import load_level_file
from soclab.levels.level import Level


@dataclass
class RecordedRun:
    """One stored run with what a replay needs (frames as column arrays)."""

    run_id: int
    session_id: int
    participant_code: str
    participant_kind: str
    level_id: str
    level_hash: str
    seed: int
    status: str
    model_params: dict[str, Any] | None
    session_config: dict[str, Any]
    frames: dict[str, np.ndarray]
    model_frames: pd.DataFrame
    probes: pd.DataFrame
    #: What ``end_run`` stored: frames recorded and their checksum (None on older runs).
    n_frames_recorded: int | None = None
    checksum_recorded: str | None = None

    @property
    def inputs(self) -> np.ndarray:
        return self.frames["input"].astype(np.int64)

    @property
    def n_ticks(self) -> int:
        return int(self.frames["tick"].size)


def load_run(run_id: int, db: Any = None) -> RecordedRun:
    """Read run ``run_id`` with its session, frames, model frames and probes (BadInput if absent)."""
    from soclab.data import read
    from soclab.data.schema import Participant, Run, Session
    from sqlalchemy import select

    stmt = (
        select(
            Run.id,
            Run.session_id,
            Run.level_id,
            Run.level_hash,
            Run.seed,
            Run.status,
            Run.n_frames,
            Run.frames_checksum,
            Session.model_params,
            Session.config,
            Participant.code.label("participant_code"),
            Participant.kind.label("participant_kind"),
        )
        .join(Session, Session.id == Run.session_id)
        .join(Participant, Participant.id == Session.participant_id)
        .where(Run.id == int(run_id))
    )
    kinds = {
        "id": "int",
        "session_id": "int",
        "level_id": "str",
        "level_hash": "str",
        "seed": "int",
        "status": "str",
        "n_frames": "Int",
        "frames_checksum": "json",  # passed through: NULL stays None
        "model_params": "json",
        "config": "json",
        "participant_code": "str",
        "participant_kind": "str",
    }
    rows = read.query(stmt, db, kinds, f"run {run_id}")
    if rows.empty:
        raise BadInput(f"run {run_id} does not exist in the database")
    row = rows.iloc[0]
    fr = read.frames(int(run_id), db)
    n_recorded = None if pd.isna(row["n_frames"]) else int(row["n_frames"])
    if fr.empty and not n_recorded:
        raise BadInput(f"run {run_id} has no frames to replay (a summaries-only simulation?)")
    for name in ("config", "model_params"):
        if row[name] is not None and not isinstance(row[name], dict):
            raise BadInput(
                f"run {run_id}: the stored session {name} is not a JSON object "
                f"({type(row[name]).__name__}): the database was altered"
            )
    return RecordedRun(
        run_id=int(row["id"]),
        session_id=int(row["session_id"]),
        participant_code=str(row["participant_code"]),
        participant_kind=str(row["participant_kind"]),
        level_id=str(row["level_id"]),
        level_hash=str(row["level_hash"]),
        seed=int(row["seed"]),
        status=str(row["status"]),
        model_params=row["model_params"],
        session_config=row["config"] or {},
        frames=frame_arrays(fr),
        model_frames=read.model_frames(int(run_id), db),
        probes=read.probes(int(run_id), db),
        n_frames_recorded=n_recorded,
        checksum_recorded=None if row["frames_checksum"] is None else str(row["frames_checksum"]),
    )


def resolve_level(run: RecordedRun, level_file: str | Path | None = None) -> Level:
    """The run's level, by id (bundled) or from ``level_file``; its content hash must match."""
    from soclab.levels.registry import resolve_id

    if level_file is not None:
        level = load_level_file(level_file)
        source = str(level_file)
    elif run.level_id in (run.session_config.get("level_files") or {}):
        # The session stored the text of the level file it was played from.
        import tomllib

        from soclab.levels.format import parse_level

        source = f"the level file stored with session {run.session_id}"
        text = run.session_config["level_files"][run.level_id]
        try:
            doc = tomllib.loads(text)
        except (TypeError, tomllib.TOMLDecodeError) as exc:
            raise BadInput(
                f"run {run.run_id}: {source} for level {run.level_id!r} is not valid TOML "
                f"({exc}): the database was altered"
            ) from None
        level = parse_level(doc, source)
    else:
        level_id = resolve_id(run.level_id)
        if level_id is None:
            raise BadInput(
                f"run {run.run_id}: level {run.level_id!r} is not a bundled level; "
                "give its file with --level FILE"
            )
        from soclab.levels.registry import bundled_levels

        level = bundled_levels()[level_id]
        source = f"bundled level {level_id}"
    if level.content_hash != run.level_hash:
        raise BadInput(
            f"run {run.run_id}: {source} has content hash {level.content_hash}, but the run was "
            f"played on a level with hash {run.level_hash}"
        )
    return level


# ------------------------------------------------------------------ re-simulation
