"""Shadow replay and the model on a recorded run (docs/design.md §7).

* **Shadow** (:func:`shadow_run`). The participant's inputs drive the engine *and*
  are fed to the model's SCL as its own motor commands, while its CCL perceives
  and decides as usual. The SCL then compares the movement those keys should have
  produced with the movement observed, so LL SoC (and, through eq. 7, HL SoC) is
  the model's sense of control along the human trajectory. At each of the
  participant's probe ticks the model's answer is stored next to the rating.
* **Model on the same run** (:func:`model_on_run`). The model plays the same level
  with the same seed, so it meets the same disturbance realisation, and is
  recorded as a model session whose config names the source run.

Shadow mechanics: the model agent (:class:`ShadowAgent`) runs its normal tick
(perceive, CCL production, SCL update) and only the last step is replaced: the key
the SCL chose is overwritten by the participant's key in the SCL's motor window
(the ring of keys whose sum is the intended displacement m_I of eq. 6). Its own
choice is kept as ``model_input`` for comparison. Because nothing else is touched,
a shadow replay of a model's own run with its own parameters and seed reproduces
that run's LL/HL SoC exactly (the imposed key equals the key it would have chosen);
a test checks this and that m_I follows the imposed keys.

Both are stored through the one model-results path, :mod:`data.model_runs`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from soclab.analysis.replay.recorded import RecordedRun
from soclab.data.model_runs import ModelRun, ModelSession, record_model_runs
from soclab.data.recorder import Recorder
from soclab.experiment.model_recording import participant_code, record_simulation
from soclab.experiment.rows import frame_columns, frame_row, model_frame_columns, probe_record
from soclab.levels.level import Level
from soclab.model.agent import SoCAgent
from soclab.model.params import ModelParams
from soclab.model.params_input import params_from_input
from soclab.model.run_loop import LevelRun, answer_probes, judgement_event
from soclab.model.simulation import TRACE_KEYS, SimulationResult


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
    probes: Sequence[tuple[int, str]] = (),
    probe_scale: str = "1-7",
) -> ShadowResult:
    """Feed logged ``inputs`` through the model's SCL/CCL as its own; internals per tick.

    The engine is stepped with the logged inputs from ``seed`` (so the trajectory
    is the participant's, bit for bit), the agent sees each tick's observation as
    it would when playing, and at every (tick, probe name) of ``probes`` the model
    answers the probe about the period its name asks about (docs/design.md §4.6),
    leaving a ``probe_judgement`` event as a model run does.
    """
    inputs = np.asarray(inputs, dtype=np.int64)
    run = LevelRun(level, [int(seed)], ShadowAgent(level, params, [int(seed)]))
    traces: dict[str, list] = {k: [] for k in TRACE_KEYS}
    own: list[int] = []
    rows: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    answers: list[dict[str, Any]] = []
    names = dict(probes)
    for u in inputs:
        own.append(int(run.decide(imposed=np.array([u]))[0]))
        res = run.step([int(u)])
        rows.append(frame_row(res))
        internals = run.agent.internals()
        for k in TRACE_KEYS:
            traces[k].append(np.asarray(internals[k])[0])
        events += [e for _, e in run.model_events()]
        if res.tick in names:
            for _, ans in answer_probes(run.agent, [(0, names[res.tick])], res.tick, probe_scale):
                answers.append(ans)
                events.append(judgement_event(ans))
        if run.retire():
            break
    return ShadowResult(
        params=params,
        traces={k: np.asarray(v) for k, v in traces.items()},
        model_input=np.asarray(own, dtype=np.int64),
        frames=frame_columns(rows),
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
        # stored JSON is input like any other: a tampered or outdated key is one line
        where = f"run {run.run_id} model_params"
        return params_from_input(run.model_params, where), "the run's own model parameters"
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
    return "shadow-" + participant_code(params).removeprefix("model-")


def record_shadow(
    rec: Recorder,
    level: Level,
    run: RecordedRun,
    result: ShadowResult,
    source_database: str | None = None,
) -> int:
    """Store a shadow replay as a model session linked to the source run; returns the run id.

    ``source_database``: the source run's database (display form) when ``rec`` records
    into another one, so that the link names both the run and where it is.
    """
    session = ModelSession(
        participant_code=shadow_code(result.params),
        model_params=result.params.to_dict(),
        config={
            "command": "replay --shadow",
            "replay": "shadow",
            "source_run_id": run.run_id,
            "source_participant": run.participant_code,
            "level": level.id,
        }
        | ({"source_database": source_database} if source_database else {}),
    )
    shadow = ModelRun(
        session=session,
        level_id=level.id,
        level_hash=level.content_hash,
        seed=run.seed,
        frames=result.frames,
        internals=model_frame_columns(result.traces),
        events=result.events,
        probes=[probe_record(a) for a in result.probe_answers],
        summary=result.summary(),
    )
    (rid,) = record_model_runs(rec, [shadow])
    return rid


def run_probes(run: RecordedRun) -> list[tuple[int, str]]:
    """(tick, probe name) of the run's probes, the first one at a tick where several are."""
    out: dict[int, str] = {}
    for _, p in run.probes.iterrows():
        out.setdefault(int(p["tick"]), str(p["probe"]))
    return sorted(out.items())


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
def model_on_run(level: Level, seed: int, params: ModelParams) -> SimulationResult:
    """The model playing ``level`` from ``seed`` (same disturbance as the recorded run)."""
    from soclab.model.simulation import simulate

    return simulate(level, params, [int(seed)], record_internals=True, record_frames=True)


def record_model_on_run(
    rec: Recorder,
    level: Level,
    run: RecordedRun,
    result: SimulationResult,
    source_database: str | None = None,
) -> int:
    """Store a model-on-run simulation as a model session linked to the source run
    (and its database, ``source_database``, when ``rec`` records into another one)."""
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
        }
        | ({"source_database": source_database} if source_database else {}),
    )
    return ids[0]
