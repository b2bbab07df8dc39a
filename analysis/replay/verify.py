"""Exact verification of a recorded run: load it, check it is whole, re-simulate it (docs/design.md §7).

A recorded run (a participant's, the bot's or a model's) is checked in three steps:

1. **Whole** (:func:`integrity_problems`). ``end_run`` stored how many frames the
   recorder was given and their checksum (:mod:`data.columns`). The stored frames
   must be that many, with ticks 1..N without a gap, and hash to that checksum:
   frames deleted at the end, in the middle or altered in place are named. A run
   recorded before those were stored, and completed, must at least end where the
   level ends.
2. **Level.** The level (looked up by the run's level id, taken from the level
   text stored with its session, or given as a file) must have the content hash
   stored on the run.
3. **Re-simulation** (:func:`verify_run`). The engine is reset with the run's seed
   and stepped with the logged inputs, one per tick. The replayed frames must equal
   the stored frames *bit for bit*; the checksum over both proves it, and the first
   tick and column that differ are named otherwise (:class:`ReplayMismatch`).

Loading a recorded run and its level is in :mod:`analysis.replay.recorded`; the model on
the same run and shadow replay are in :mod:`analysis.replay.shadow`; rendering is in
:mod:`analysis.replay.render`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from soclab.analysis.replay.recorded import RecordedRun
from soclab.common.clock import DT
from soclab.common.errors import BadInput
from soclab.data.columns import CHECKSUM_SCHEME, FRAME_DATA_COLUMNS, canonical, frames_checksum
from soclab.data.integrity import run_problems
from soclab.experiment.rows import frame_columns, frame_row
from soclab.levels.level import Level
from soclab.model.run_loop import LevelRun


class ReplayMismatch(RuntimeError):
    """Re-simulation differs from the stored frames; names the first tick and column."""

    def __init__(self, message: str, tick: int, column: str, recorded: Any, replayed: Any) -> None:
        super().__init__(message)
        self.tick, self.column = tick, column
        self.recorded, self.replayed = recorded, replayed

    def as_dict(self) -> dict[str, Any]:
        return {
            "message": str(self),
            "tick": self.tick,
            "column": self.column,
            "recorded": self.recorded,
            "replayed": self.replayed,
        }


def resimulate(
    level: Level, seed: int, inputs: Sequence[int] | np.ndarray
) -> dict[str, np.ndarray]:
    """Step a fresh engine from ``seed`` with one logged input per tick; frames as columns.

    Stops early when the level ends (later inputs would have nothing to move), so
    a recording that goes on past the end shows as a length mismatch.
    """
    return _resimulate(level, seed, inputs)[0]


def _resimulate(
    level: Level, seed: int, inputs: Sequence[int] | np.ndarray
) -> tuple[dict[str, np.ndarray], bool]:
    """:func:`resimulate`, and whether the level ended at the last step."""
    inputs = np.asarray(inputs, dtype=np.int64)
    if inputs.size and np.any(np.abs(inputs) > 1):
        bad = int(np.flatnonzero(np.abs(inputs) > 1)[0])
        raise BadInput(f"logged input {int(inputs[bad])} at row {bad} is not -1, 0 or 1")
    run = LevelRun(level, [int(seed)])
    rows: list[dict[str, Any]] = []
    ended = False
    for u in inputs:
        rows.append(frame_row(run.step([int(u)])))
        ended = run.retire()
        if ended:
            break
    return frame_columns(rows), ended


def _plain(v: Any) -> Any:
    return v.item() if hasattr(v, "item") else v


def compare_frames(
    recorded: Mapping[str, np.ndarray],
    replayed: Mapping[str, np.ndarray],
    *,
    run_id: int | None = None,
    steer_speed: float | None = None,
) -> None:
    """Raise :class:`ReplayMismatch` at the first tick/column where the two differ."""
    what = f"run {run_id}: " if run_id is not None else ""
    n_rec, n_rep = recorded["tick"].size, replayed["tick"].size
    n = min(n_rec, n_rep)
    first_row, first_col = n, None
    for name in FRAME_DATA_COLUMNS:
        a = canonical(name, recorded[name][:n])
        b = canonical(name, replayed[name][:n])
        diff = np.flatnonzero(a != b)
        if diff.size and diff[0] < first_row:
            first_row, first_col = int(diff[0]), name
    if first_col is not None:
        tick = int(recorded["tick"][first_row])
        rec_v = _plain(recorded[first_col][first_row])
        rep_v = _plain(replayed[first_col][first_row])
        hint = ""
        if first_col == "x" and steer_speed:
            step = steer_speed * DT
            k = (float(rec_v) - float(rep_v)) / step
            if abs(k - round(k)) < 1e-6 and round(k) != 0:
                hint = (
                    f"; the difference is {round(k):+d} tick(s) of steering, "
                    f"so the input logged at tick {tick} does not match the recorded movement"
                )
        raise ReplayMismatch(
            f"{what}replay differs from the recorded frames at tick {tick}, column "
            f"{first_col} (recorded {rec_v!r}, replayed {rep_v!r}){hint}",
            tick,
            first_col,
            rec_v,
            rep_v,
        )
    if n_rec != n_rep:
        if n_rec > n_rep:
            tick = int(recorded["tick"][n])
            msg = f"{what}the recording goes on to tick {int(recorded['tick'][-1])} after the level ended at tick {int(replayed['tick'][-1])}"
            raise ReplayMismatch(msg, tick, "tick", tick, None)
        # n_rec < n_rep cannot happen: resimulate takes one input per recorded row


@dataclass
class ReplayCheck:
    """Outcome of an exact re-simulation."""

    run_id: int
    level_id: str
    level_hash: str
    seed: int
    n_ticks: int
    checksum_recorded: str
    checksum_replayed: str
    verified: bool
    complete: bool
    n_frames_recorded: int | None = None
    checksum_stored: str | None = None
    mismatch: dict[str, Any] | None = None
    replayed: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {
            "run_id": self.run_id,
            "level_id": self.level_id,
            "level_hash": self.level_hash,
            "seed": self.seed,
            "n_ticks": self.n_ticks,
            "checksum_scheme": CHECKSUM_SCHEME,
            "checksum_recorded": self.checksum_recorded,
            "checksum_replayed": self.checksum_replayed,
            "n_frames_recorded": self.n_frames_recorded,
            "checksum_stored": self.checksum_stored,
            "verified": self.verified,
            "level_completed": self.complete,
            "mismatch": self.mismatch,
        }


def integrity_problems(run: RecordedRun) -> list[str]:
    """What is missing or altered in the stored frames (step 1 of the module docstring)."""
    ticks = run.frames["tick"]
    n = int(ticks.size)
    out = run_problems(
        run.run_id,
        run.n_frames_recorded,
        run.checksum_recorded,
        n,
        frames_checksum(run.frames) if run.checksum_recorded is not None else None,
    )
    if out and run.n_frames_recorded is not None and n < run.n_frames_recorded:
        last = int(ticks[-1]) if n else 0
        if n == 0 or np.array_equal(ticks, np.arange(1, n + 1)):
            out[0] += (
                f": ticks {last + 1}..{run.n_frames_recorded} are missing at the end "
                f"(the stored frames stop at tick {last})"
            )
    return out


def verify_run(run: RecordedRun, level: Level, *, raise_on_mismatch: bool = True) -> ReplayCheck:
    """Check the run is whole, re-simulate it on ``level``, compare frame by frame and by checksum."""
    ticks = run.frames["tick"]
    expected = np.arange(1, ticks.size + 1)
    replayed, ended = _resimulate(level, run.seed, run.inputs)
    check = ReplayCheck(
        run_id=run.run_id,
        level_id=level.id,
        level_hash=level.content_hash,
        seed=run.seed,
        n_ticks=run.n_ticks,
        checksum_recorded=frames_checksum(run.frames),
        checksum_replayed=frames_checksum(replayed),
        verified=False,
        complete=bool(replayed["y"].size and replayed["y"][-1] >= level.length),
        n_frames_recorded=run.n_frames_recorded,
        checksum_stored=run.checksum_recorded,
        replayed=replayed,
    )
    try:
        problems = integrity_problems(run)
        counted = run.n_frames_recorded is not None and run.n_frames_recorded != ticks.size
        if problems and counted:  # frames are missing: nothing to compare them with
            last = int(ticks[-1]) if ticks.size else 0
            raise ReplayMismatch(
                "; ".join(problems), last + 1, "frames", run.n_frames_recorded, None
            )
        if not np.array_equal(ticks, expected):
            bad = int(np.flatnonzero(ticks != expected)[0])
            raise ReplayMismatch(
                f"run {run.run_id}: recorded ticks are not 1..{ticks.size}: "
                f"row {bad} holds tick {int(ticks[bad])}, expected {bad + 1} (a frame is missing)",
                int(bad + 1),
                "tick",
                int(ticks[bad]),
                int(bad + 1),
            )
        try:
            compare_frames(run.frames, replayed, run_id=run.run_id, steer_speed=level.steer_speed)
        except ReplayMismatch as exc:
            if problems:  # altered in place: say where, and that the checksum caught it too
                exc.args = (f"{exc.args[0]}; {problems[0]}",)
            raise
        if problems:
            raise ReplayMismatch(
                problems[0], int(ticks[-1]), "checksum", run.checksum_recorded, None
            )
        if check.checksum_recorded != check.checksum_replayed:  # pragma: no cover - belt and braces
            raise ReplayMismatch(
                f"run {run.run_id}: frame checksums differ", int(ticks[-1]), "checksum", None, None
            )
        if run.status == "completed" and run.n_frames_recorded is None and not ended:
            last = int(ticks[-1])
            raise ReplayMismatch(
                f"run {run.run_id}: completed, but its frames stop at tick {last}, before the "
                "level ends: frames are missing at the end (no frame count was stored to say how many)",
                last + 1,
                "frames",
                None,
                last,
            )
    except ReplayMismatch as exc:
        check.mismatch = exc.as_dict()
        if raise_on_mismatch:
            raise
        return check
    check.verified = True
    return check


def run_measures(inputs: np.ndarray, crash: np.ndarray) -> dict[str, Any]:
    """Crashes and strategy changes of one run with the shared measures (:mod:`analysis.measures`)."""
    from soclab.analysis import measures

    u = np.asarray(inputs, dtype=np.int64)
    return {
        "crashes": int(measures.crashes(np.asarray(crash, dtype=bool))),
        "strategy_changes": int(measures.count_strategy_changes(u[None, :])[0]),
    }
