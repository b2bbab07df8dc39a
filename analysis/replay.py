"""Replay a recorded run: exact re-simulation, the model on the same run, and shadow (SPEC §7).

Three things can be done with a recorded run (a participant's, the bot's or a model's):

* **Exact re-simulation** (:func:`verify_run`). The level (looked up by the run's
  level id, or given as a file) must have the content hash stored on the run; the
  engine is reset with the run's seed and stepped with the logged inputs, one per
  tick. The replayed frames must equal the stored frames *bit for bit*; a SHA-256
  checksum over both proves it (:func:`frames_checksum`), and the first tick and
  column that differ are named otherwise (:class:`ReplayMismatch`).
* **Model on the same run** (:func:`model_on_run`). The model plays the same level
  with the same seed — so it meets the same disturbance realisation — and is
  recorded as a model session whose config names the source run.
* **Shadow** (:func:`shadow_run`). The participant's inputs drive the engine *and*
  are fed to the model's SCL as its own motor commands, while its CCL perceives
  and decides as usual. The SCL then compares the movement those keys should have
  produced with the movement observed, so LL SoC (and, through eq. 7, HL SoC) is
  the model's sense of control along the human trajectory. At each of the
  participant's probe ticks the model's answer is stored next to the rating.

Checksum scheme (``soclab-frames-v1``): SHA-256 over, per column in the order
``tick, t, x, y, input, drift, crash, suspended``, the column name in ASCII
followed by the column's values as little-endian ``int64`` (tick), ``float64``
(t, x, y, drift), ``int8`` (input) or ``uint8`` (crash, suspended). Floats are
canonicalised by adding ``0.0`` (so ``-0.0`` and ``0.0``, which SQLite may store
alike, hash alike); nothing else is rounded, so equal checksums mean bit-equal
trajectories.

Shadow mechanics: the model agent (:class:`ShadowAgent`) runs its normal tick —
perceive, CCL production, SCL update — and only the last step is replaced: the key
the SCL chose is overwritten by the participant's key in the SCL's motor window
(the ring of keys whose sum is the intended displacement m_I of eq. 6). Its own
choice is kept as ``model_input`` for comparison. Because nothing else is touched,
a shadow replay of a model's own run with its own parameters and seed reproduces
that run's LL/HL SoC exactly (the imposed key equals the key it would have chosen);
a test checks this and that m_I follows the imposed keys.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from soclab.common.errors import BadInput
from soclab.levels.engine import DT, Engine
from soclab.levels.format import Level, load_level_file
from soclab.model.agent import TRACE_KEYS, SoCAgent
from soclab.model.params import ModelParams

#: Engine frame columns in checksum order, with their canonical dtype.
FRAME_COLUMNS: tuple[tuple[str, str], ...] = (
    ("tick", "<i8"),
    ("t", "<f8"),
    ("x", "<f8"),
    ("y", "<f8"),
    ("input", "<i1"),
    ("drift", "<f8"),
    ("crash", "u1"),
    ("suspended", "u1"),
)
CHECKSUM_SCHEME = "soclab-frames-v1"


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


# ----------------------------------------------------------------------------- loading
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
        "model_params": "json",
        "config": "json",
        "participant_code": "str",
        "participant_kind": "str",
    }
    rows = read.query(stmt, db, kinds)
    if rows.empty:
        raise BadInput(f"run {run_id} does not exist in the database")
    row = rows.iloc[0]
    fr = read.frames(int(run_id), db)
    if fr.empty:
        raise BadInput(f"run {run_id} has no frames to replay (a summaries-only simulation?)")
    frames = {name: fr[name].to_numpy() for name, _ in FRAME_COLUMNS}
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
        frames=frames,
        model_frames=read.model_frames(int(run_id), db),
        probes=read.probes(int(run_id), db),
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
        level = parse_level(tomllib.loads(text), source)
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
def _canonical(name: str, dtype: str, values: np.ndarray) -> np.ndarray:
    arr = np.asarray(values)
    if dtype == "<f8":
        arr = arr.astype(np.float64) + 0.0  # -0.0 -> 0.0
    return np.ascontiguousarray(arr.astype(dtype))


def frames_checksum(frames: Mapping[str, np.ndarray]) -> str:
    """SHA-256 of the frame columns under the ``soclab-frames-v1`` scheme (module docstring)."""
    h = hashlib.sha256(CHECKSUM_SCHEME.encode())
    for name, dtype in FRAME_COLUMNS:
        h.update(name.encode())
        h.update(_canonical(name, dtype, frames[name]).tobytes())
    return h.hexdigest()


def resimulate(
    level: Level, seed: int, inputs: Sequence[int] | np.ndarray
) -> dict[str, np.ndarray]:
    """Step a fresh engine from ``seed`` with one logged input per tick; frames as columns.

    Stops early when the level ends (later inputs would have nothing to move), so
    a recording that goes on past the end shows as a length mismatch.
    """
    eng = Engine(level, 1)
    eng.reset([int(seed)])
    inputs = np.asarray(inputs, dtype=np.int64)
    if inputs.size and np.any(np.abs(inputs) > 1):
        bad = int(np.flatnonzero(np.abs(inputs) > 1)[0])
        raise BadInput(f"logged input {int(inputs[bad])} at row {bad} is not -1, 0 or 1")
    cols: dict[str, list] = {name: [] for name, _ in FRAME_COLUMNS}
    for u in inputs:
        res = eng.step([int(u)])
        cols["tick"].append(res.tick)
        cols["t"].append(res.t)
        cols["x"].append(res.x[0])
        cols["y"].append(res.y[0])
        cols["input"].append(int(u))
        cols["drift"].append(res.drift[0])
        cols["crash"].append(bool(res.crashed[0]))
        cols["suspended"].append(bool(res.suspended[0]))
        if res.terminated[0] or res.truncated[0]:
            break
    return {
        name: np.asarray(v, dtype=dtype)
        for (name, dtype), v in zip(FRAME_COLUMNS, cols.values(), strict=True)
    }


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
    for name, dtype in FRAME_COLUMNS:
        a = _canonical(name, dtype, recorded[name][:n])
        b = _canonical(name, dtype, replayed[name][:n])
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
            "verified": self.verified,
            "level_completed": self.complete,
            "mismatch": self.mismatch,
        }


def verify_run(run: RecordedRun, level: Level, *, raise_on_mismatch: bool = True) -> ReplayCheck:
    """Re-simulate ``run`` on ``level`` and compare frame by frame and by checksum."""
    ticks = run.frames["tick"]
    expected = np.arange(1, ticks.size + 1)
    replayed = resimulate(level, run.seed, run.inputs)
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
        replayed=replayed,
    )
    try:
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
        compare_frames(run.frames, replayed, run_id=run.run_id, steer_speed=level.steer_speed)
        if check.checksum_recorded != check.checksum_replayed:  # pragma: no cover - belt and braces
            raise ReplayMismatch(
                f"run {run.run_id}: frame checksums differ", int(ticks[-1]), "checksum", None, None
            )
    except ReplayMismatch as exc:
        check.mismatch = exc.as_dict()
        if raise_on_mismatch:
            raise
        return check
    check.verified = True
    return check


# --------------------------------------------------------------------------- shadow
class ShadowAgent(SoCAgent):
    """A :class:`SoCAgent` whose motor commands are imposed from outside (shadow replay).

    ``act(obs, imposed)`` runs the agent's normal tick and then replaces, in the
    SCL's motor window, the key it chose by ``imposed``: the SCL's intended
    displacement m_I (the window sum of keys × steer × dt) and everything that
    depends on it from the next tick on use the imposed keys. The agent's own
    choice is returned and kept in ``own_action``.
    """

    def act(self, obs, imposed: np.ndarray | None = None) -> np.ndarray:  # type: ignore[override]
        own = super().act(obs)
        self.own_action = own.copy()
        if imposed is not None:
            self.scl.impose_executed(np.asarray(imposed, dtype=np.int64).reshape(self.n), own)
        return own


@dataclass
class ShadowResult:
    """Model internals along a replayed trajectory, per tick (arrays of length T)."""

    params: ModelParams
    traces: dict[str, np.ndarray]
    model_input: np.ndarray
    frames: dict[str, np.ndarray]
    events: list[dict[str, Any]]
    probe_answers: list[dict[str, Any]]

    def summary(self) -> dict[str, Any]:
        hl = self.traces["hl_soc"]
        return {
            "params": {
                "variant": self.params.variant,
                "k": self.params.k,
                "threshold": self.params.threshold,
            },
            "ticks": int(self.model_input.size),
            "mean_ll_soc": float(np.mean(self.traces["ll_soc"])) if self.model_input.size else None,
            "mean_hl_soc": None if np.all(np.isnan(hl)) else float(np.nanmean(hl)),
            "agreement_with_own_choice": float(np.mean(self.model_input == self.frames["input"]))
            if self.model_input.size
            else None,
            "strategy_selections": sum(1 for e in self.events if e["kind"] == "strategy_selected"),
        }


def shadow_run(
    level: Level,
    seed: int,
    inputs: Sequence[int] | np.ndarray,
    params: ModelParams,
    *,
    probe_ticks: Sequence[int] = (),
    probe_scale: str = "1-7",
) -> ShadowResult:
    """Feed logged ``inputs`` through the model's SCL/CCL as its own; internals per tick.

    The engine is stepped with the logged inputs from ``seed`` (so the trajectory
    is the participant's, bit for bit), the agent sees each tick's observation as
    it would when playing, and at every tick in ``probe_ticks`` the model answers
    the probe (SPEC §4.6).
    """
    inputs = np.asarray(inputs, dtype=np.int64)
    eng = Engine(level, 1)
    obs = eng.reset([int(seed)])
    agent = ShadowAgent(level, params, [int(seed)])
    agent.reset(obs)
    traces: dict[str, list] = {k: [] for k in TRACE_KEYS}
    own: list[int] = []
    cols: dict[str, list] = {name: [] for name, _ in FRAME_COLUMNS}
    events: list[dict[str, Any]] = []
    answers: list[dict[str, Any]] = []
    want = {int(t) for t in probe_ticks}
    for u in inputs:
        agent.act(obs, imposed=np.array([u]))
        own.append(int(agent.own_action[0]))
        res = eng.step([int(u)])
        obs = eng.observe()
        internals = agent.internals()
        for k in TRACE_KEYS:
            traces[k].append(np.asarray(internals[k])[0])
        for name, _ in FRAME_COLUMNS:
            src = {"tick": res.tick, "t": res.t, "input": int(u)}
            if name in src:
                cols[name].append(src[name])
            else:
                attr = {"crash": "crashed"}.get(name, name)
                cols[name].append(getattr(res, attr)[0])
        for ev in agent.events():
            e = {k: v for k, v in ev.items() if k != "agent"}
            e["tick"] = res.tick
            events.append(e)
        if res.tick in want:
            ans = agent.answer_probe(probe_scale)
            hl = float(ans["hl_soc"][0])
            answers.append(
                {
                    "tick": res.tick,
                    "rating": float(ans["rating"][0]),
                    "ll_soc": float(ans["ll_soc"][0]),
                    "hl_soc": None if np.isnan(hl) else hl,
                    "scale": probe_scale,
                }
            )
        if res.terminated[0] or res.truncated[0]:
            break
    return ShadowResult(
        params=params,
        traces={k: np.asarray(v) for k, v in traces.items()},
        model_input=np.asarray(own, dtype=np.int64),
        frames={
            name: np.asarray(v, dtype=dtype)
            for (name, dtype), v in zip(FRAME_COLUMNS, cols.values(), strict=True)
        },
        events=events,
        probe_answers=answers,
    )


def shadow_params_for(run: RecordedRun, db: Any = None) -> tuple[ModelParams, str]:
    """Parameters for a shadow replay of ``run``, and where they came from.

    A model's own run uses its session's parameters; a participant uses their
    latest full-model fit if there is one, else the paper's middle cell
    (K = 0.5, threshold = 0.5).
    """
    if run.model_params:
        return ModelParams(**run.model_params).validated(), "the run's own model parameters"
    from soclab.data import read

    fits = read.fits(db)
    if len(fits):
        mine = fits[
            (fits["participant_code"] == run.participant_code) & (fits["model_variant"] == "full")
        ]
        if len(mine):
            p = mine.iloc[-1]["params"]
            return (
                ModelParams.full(k=float(p["k"]), threshold=float(p["threshold"])),
                f"fit {int(mine.iloc[-1]['id'])} of {run.participant_code}",
            )
    return ModelParams.full(k=0.5, threshold=0.5), "default K=0.5, threshold=0.5 (no fit stored)"


def shadow_code(params: ModelParams) -> str:
    """Participant code of shadow sessions, e.g. ``shadow-full-k50-t30``."""
    from soclab.model.recording import participant_code

    return "shadow-" + participant_code(params).removeprefix("model-")


def record_shadow(rec: Any, level: Level, run: RecordedRun, result: ShadowResult) -> int:
    """Store a shadow replay as a model session linked to the source run; returns the run id."""
    from soclab.model.recording import PROBE_QUESTION, record_model_traces

    sid = rec.start_session(
        participant_code=shadow_code(result.params),
        kind="model",
        mode="sim",
        master_seed=0,
        config={
            "command": "replay --shadow",
            "replay": "shadow",
            "source_run_id": run.run_id,
            "source_participant": run.participant_code,
            "level": level.id,
        },
        model_params=result.params.to_dict(),
    )
    rid = rec.start_run(
        sid, level_id=level.id, level_hash=level.content_hash, seed=run.seed, order=0
    )
    fr = result.frames
    n = fr["tick"].size
    if n:
        rec.record_frames(
            rid,
            tick=fr["tick"],
            t=fr["t"],
            x=fr["x"],
            y=fr["y"],
            input=fr["input"],
            drift=fr["drift"],
            crash=fr["crash"].astype(bool),
            suspended=fr["suspended"].astype(bool),
        )
        record_model_traces(rec, rid, fr["tick"], result.traces)
    for ev in result.events:
        payload = {k: v for k, v in ev.items() if k not in ("kind", "tick")}
        rec.record_event(rid, int(ev["tick"]), ev["kind"], payload=payload)
    by_tick = {}
    if len(run.probes):
        for _, p in run.probes.iterrows():
            by_tick.setdefault(int(p["tick"]), str(p["probe"]))
    for ans in result.probe_answers:
        rec.record_probe(
            rid,
            tick=int(ans["tick"]),
            probe=by_tick.get(int(ans["tick"]), "probe"),
            question=PROBE_QUESTION,
            scale=ans["scale"],
            rating=ans["rating"],
            respondent="model",
            ll_soc=ans["ll_soc"],
            hl_soc=ans["hl_soc"],
        )
    rec.end_run(rid, status="completed", summary=result.summary())
    rec.end_session(sid, status="completed")
    return rid


def probe_comparison(run: RecordedRun, result: ShadowResult) -> list[dict[str, Any]]:
    """The participant's probe ratings next to the shadow model's SoC at the same ticks."""
    answers = {a["tick"]: a for a in result.probe_answers}
    out = []
    if len(run.probes) == 0:
        return out
    for _, p in run.probes.iterrows():
        if p["respondent"] == "model" and run.participant_kind != "model":
            continue
        a = answers.get(int(p["tick"]))
        out.append(
            {
                "tick": int(p["tick"]),
                "probe": str(p["probe"]),
                "scale": str(p["scale"]),
                "rating": float(p["rating"]),
                "model_rating": None if a is None else a["rating"],
                "model_ll_soc": None if a is None else a["ll_soc"],
                "model_hl_soc": None if a is None else a["hl_soc"],
            }
        )
    return out


# -------------------------------------------------------------------- model on run
def model_on_run(level: Level, seed: int, params: ModelParams):
    """The model playing ``level`` from ``seed`` (same disturbance as the recorded run)."""
    from soclab.model.agent import simulate

    return simulate(level, params, [int(seed)], record_internals=True, record_frames=True)


def record_model_on_run(rec: Any, level: Level, run: RecordedRun, result) -> int:
    """Store a model-on-run simulation as a model session linked to the source run."""
    from soclab.model.recording import record_simulation

    ids = record_simulation(
        rec,
        level,
        result,
        master_seed=0,
        config={
            "command": "replay --model",
            "replay": "model",
            "source_run_id": run.run_id,
            "source_participant": run.participant_code,
        },
    )
    return ids[0]


def run_measures(inputs: np.ndarray, crash: np.ndarray) -> dict[str, Any]:
    """Crashes and strategy changes of one run with the shared measures (:mod:`analysis.measures`)."""
    from soclab.analysis import measures

    u = np.asarray(inputs, dtype=np.int64)
    return {
        "crashes": int(measures.crashes(np.asarray(crash, dtype=bool))),
        "strategy_changes": int(measures.count_strategy_changes(u[None, :])[0]),
    }


# ------------------------------------------------------------------------- render
def _find_video_writer() -> str | None:
    try:
        import imageio.v2  # noqa: F401

        return "imageio"
    except ImportError:
        pass
    if shutil.which("ffmpeg"):
        return "ffmpeg"
    return None


def render_run(
    level: Level,
    frames: Mapping[str, np.ndarray],
    out_dir: str | Path,
    *,
    every: int = 6,
    traces: Mapping[str, np.ndarray] | None = None,
    label: str = "",
    video: bool = True,
) -> dict[str, Any]:
    """Write every ``every``-th tick as a PNG (and a video if imageio or ffmpeg is available).

    Each image is the shared game view (:class:`levels.render.Renderer`) with a
    strip below: the steering input as a bar (left/right), and — when ``traces``
    holds ``ll_soc``/``hl_soc`` — the LL (cyan) and HL (magenta) SoC of the last
    4 s as lines, with the current values as bars.
    """
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import pygame
    from soclab.levels.render import Renderer

    if every < 1:
        raise BadInput(f"--every {every}: must be >= 1")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--render {out}: cannot create the directory: {exc}") from None
    if not pygame.font.get_init():
        pygame.font.init()
    renderer = Renderer(level, hud=True)
    w, h = renderer.size
    strip = 90
    canvas = pygame.Surface((w, h + strip))
    font = pygame.font.Font(None, 18)
    n = int(frames["tick"].size)
    crash_ticks = np.flatnonzero(frames["crash"].astype(bool))
    ll = None if traces is None else np.asarray(traces.get("ll_soc"), dtype=float)
    hl = (
        None
        if traces is None or traces.get("hl_soc") is None
        else np.asarray(traces["hl_soc"], dtype=float)
    )
    paths: list[str] = []
    window = 240
    for i in range(0, n, every):
        crashes = int(np.searchsorted(crash_ticks, i, side="right"))
        flash = bool(crash_ticks.size and np.any((i - crash_ticks >= 0) & (i - crash_ticks < 12)))
        view = renderer.draw(
            float(frames["x"][i]),
            float(frames["y"][i]),
            crashes=crashes,
            crash_flash=flash,
            suspended=bool(frames["suspended"][i]),
            tick=int(frames["tick"][i]),
            text=f"{label} t={float(frames['t'][i]):.2f}s".strip(),
        )
        canvas.fill((12, 12, 20))
        canvas.blit(view, (0, 0))
        y0 = h + 8
        # steering input: a bar to the left or right of the centre
        u = int(frames["input"][i])
        cx = 60
        pygame.draw.rect(canvas, (60, 60, 70), (cx - 40, y0, 80, 14), 1)
        if u:
            pygame.draw.rect(canvas, (240, 200, 60), (cx if u > 0 else cx - 38, y0 + 2, 38, 10))
        canvas.blit(font.render("input", True, (200, 200, 200)), (cx - 40, y0 + 18))
        if ll is not None and ll.size:
            lo = max(0, i - window)
            x_left, x_right, top, bot = 130, w - 70, y0, y0 + strip - 28
            pygame.draw.rect(canvas, (40, 40, 52), (x_left, top, x_right - x_left, bot - top), 1)
            for series, colour in ((ll, (80, 220, 240)), (hl, (230, 90, 220))):
                if series is None or np.all(np.isnan(series[lo : i + 1])):
                    continue
                seg = series[lo : i + 1]
                xs = (
                    x_left
                    + (np.arange(seg.size) + (window - (i - lo))) * (x_right - x_left) / window
                )
                ys = bot - np.nan_to_num(seg, nan=0.0) * (bot - top)
                if seg.size > 1:
                    pygame.draw.lines(canvas, colour, False, list(zip(xs, ys, strict=True)), 2)
            for j, (name, series, colour) in enumerate(
                (("LL", ll, (80, 220, 240)), ("HL", hl, (230, 90, 220)))
            ):
                if series is None or np.isnan(series[i]):
                    continue
                bx = w - 60 + j * 28
                hgt = float(series[i]) * (bot - top)
                pygame.draw.rect(canvas, colour, (bx, bot - hgt, 18, hgt))
                canvas.blit(font.render(name, True, colour), (bx, bot + 2))
        path = out / f"frame_{int(frames['tick'][i]):05d}.png"
        pygame.image.save(canvas, str(path))
        paths.append(str(path))
    info: dict[str, Any] = {
        "dir": str(out),
        "png_frames": len(paths),
        "every": every,
        "video": None,
    }
    writer = _find_video_writer() if video else None
    fps = max(1, round(60 / every))
    if not video:
        info["video_note"] = "video not requested"
    elif writer is None:
        info["video_note"] = "video skipped: neither imageio nor an ffmpeg binary is available"
    elif paths:
        target = out / "replay.mp4"
        try:
            if writer == "imageio":
                import imageio.v2 as imageio

                with imageio.get_writer(str(target), fps=fps) as wr:
                    for p in paths:
                        wr.append_data(imageio.imread(p))
            else:
                subprocess.run(
                    [
                        "ffmpeg",
                        "-y",
                        "-loglevel",
                        "error",
                        "-framerate",
                        str(fps),
                        "-pattern_type",
                        "glob",
                        "-i",
                        str(out / "frame_*.png"),
                        "-pix_fmt",
                        "yuv420p",
                        "-vf",
                        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                        str(target),
                    ],
                    check=True,
                    capture_output=True,
                    timeout=600,
                )
            info["video"] = str(target)
        except Exception as exc:  # noqa: BLE001 - a video is a convenience; PNGs are written
            info["video_note"] = f"video skipped: {writer} failed: {exc}"
    return info
