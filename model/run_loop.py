"""One level run, tick by tick: the engine, the model stepping it, and the model's probe answers.

Every place that drives the engine goes through :class:`LevelRun`: ``simulate`` (a batch
of model runs, :mod:`model.simulation`), the participant app (one run; a model's keys
pass through the app's keyboard before they reach the engine), shadow replay (logged
keys imposed on the model) and exact replay (logged keys, no model). Each tick is::

    u = run.decide()        # the agent's keys from this tick's view (or the app's, the log's)
    res = run.step(u)       # the engine's one step; the next view is observed
    run.model_events()      # the model's events of the tick, per run still going
    run.probes_due()        # the level probes that fell due (and end-of-trial on a time limit)
    run.retire()            # runs that ended stop counting

A probe is answered by :func:`answer_probes` with the model's retrospective judgement
(docs/design.md §4.6); :func:`judgement_event` is the ``probe_judgement`` event every
answer leaves beside the rating, so that a database keeps the judgement and its parts.
The step result's field names are the frame table's column names (``input``, ``crash``),
so turning a tick into a database row (:mod:`experiment.rows`) renames nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from soclab.levels.engine import Engine
from soclab.levels.level import Level
from soclab.levels.observation import Observation, StepResult
from soclab.levels.study import END_OF_TRIAL
from soclab.model import judgement
from soclab.model.agent import TRIAL_PROBES, SoCAgent
from soclab.model.npfast import count_nonzero

#: The two periods a probe question can be about (docs/design.md §4.6).
SCOPES = ("since_last", "trial")


def probe_scope(name: str) -> str:
    """The period the probe ``name`` asks about: ``trial`` for an end-of-trial or end-of-level
    question, else ``since_last`` (the time since the previous probe)."""
    return "trial" if name in TRIAL_PROBES else "since_last"


class LevelRun:
    """A batch of runs on one level: the engine, reset to ``seeds``, and optionally a model.

    ``agent`` (a :class:`SoCAgent` or a subclass, or None) is reset from the engine's
    first observation. ``active`` marks the runs that have not ended; ``res`` is the
    last step's result and ``obs`` the view after it.
    """

    def __init__(
        self,
        level: Level,
        seeds: Sequence[int | np.random.SeedSequence],
        agent: SoCAgent | None = None,
        engine: Any = None,
    ) -> None:
        self.level = level
        self.n = len(seeds)
        #: ``engine``: one with ``len(seeds)`` ships standing in for ``Engine(level)``
        #: (the fit's bank steps variants of the level that differ only in drift and
        #: input noise, each on its own engine, under one model batch)
        self.engine = Engine(level, n_ships=self.n) if engine is None else engine
        self.obs: Observation = self.engine.reset(list(seeds))
        self.agent = agent
        if agent is not None:
            agent.reset(self.obs)
        self.active = np.ones(self.n, dtype=bool)
        #: True while no run has ended (the masks of the hot path are then skipped).
        self.all_active = True
        self.res: StepResult | None = None
        names = [p.name for p in level.probes]
        self._end_probe = names.index(END_OF_TRIAL) if END_OF_TRIAL in names else None

    def decide(self, **kw: Any) -> np.ndarray:
        """The model's keys for this tick, from this tick's view (``kw`` go to ``act``)."""
        return self.agent.act(self.obs, **kw)

    def step(self, u: np.ndarray | Sequence[int]) -> StepResult:
        """Step the engine with ``u`` and observe the next view; the step's result."""
        self.res = res = self.engine.step(u)
        self.obs = self.engine.observe()
        return res

    def model_events(self) -> list[tuple[int, dict[str, Any]]]:
        """This tick's model events of the runs still going, as (run index, event with tick)."""
        out = []
        tick = self.res.tick
        for ev in self.agent.events():
            i = ev["agent"]
            if self.active[i]:
                e = {k: v for k, v in ev.items() if k != "agent"}
                e["tick"] = tick
                out.append((i, e))
        return out

    def probes_due(self) -> list[tuple[int, int]]:
        """(run index, level probe index) of the probes that fell due this tick.

        A run cut short by the level's time limit still gets the level's end-of-trial
        question at the tick it ends, as the participant app asks it.
        """
        res = self.res
        due = np.flatnonzero(res.probe >= 0) if res.probe.max() >= 0 else ()
        asked = [(int(i), int(res.probe[i])) for i in due]
        if self._end_probe is not None and count_nonzero(res.truncated):
            asked += [(int(i), self._end_probe) for i in np.flatnonzero(res.truncated)]
        return asked

    def retire(self) -> bool:
        """Runs that ended this tick stop being active; True when none is left."""
        ended = self.res.terminated | self.res.truncated
        if count_nonzero(ended):
            self.active = self.active & ~ended
            self.all_active = False
            return not count_nonzero(self.active)
        return False


def answer_probes(
    agent: SoCAgent, asked: Sequence[tuple[int, str]], tick: int, scale: str
) -> list[tuple[int, dict[str, Any]]]:
    """The model's answers to the (run index, probe name) pairs asked at ``tick``.

    Returns (position in ``asked``, answer) pairs, in answering order. One :meth:`SoCAgent.answer_probe` call per scope (since-last questions first), so
    that a batch is asked as a single run would be. Each answer holds the probe's
    ``tick``, ``name``, ``scale``, ``rating``, the raw ``ll_soc``/``hl_soc`` at the
    probe (None for no HL SoC), the ``judgement`` with its peak-end parts ``worst`` and
    ``final``, and the ``scope``.
    """
    out: list[tuple[int, dict[str, Any]]] = []
    for scope in SCOPES:
        pairs = [(j, i, name) for j, (i, name) in enumerate(asked) if probe_scope(name) == scope]
        if not pairs:
            continue
        ans = agent.answer_probe(scale, scope, [i for _, i, _ in pairs])
        for a, (j, _, name) in enumerate(pairs):
            hl = float(ans["hl_soc"][a])
            out.append(
                (
                    j,
                    {
                        "tick": int(tick),
                        "name": name,
                        "scale": scale,
                        "rating": float(ans["rating"][a]),
                        "ll_soc": float(ans["ll_soc"][a]),
                        "hl_soc": None if np.isnan(hl) else hl,
                        "judgement": float(ans["judgement"][a]),
                        "worst": float(ans["worst"][a]),
                        "final": float(ans["final"][a]),
                        "scope": scope,
                    },
                )
            )
    return out


def judgement_event(answer: dict[str, Any]) -> dict[str, Any]:
    """The ``probe_judgement`` event of a probe answer: form, scope, judgement and its parts."""
    return {
        "kind": "probe_judgement",
        "probe": answer["name"],
        "form": judgement.DEFAULT_FORM,
        "scope": answer["scope"],
        "judgement": answer["judgement"],
        "worst": answer["worst"],
        "final": answer["final"],
        "tick": answer["tick"],
    }
