"""The model answers probes with a retrospective judgement (model/agent.py, design §4.6).

The answer integrates the model's own LL/HL SoC, crashes and strategy changes over the
period the probe asks about, by model/judgement.py's chosen form, and maps it onto the
scale; simulate() also asks a study's end-of-trial question when a time limit ends a run.
"""

from __future__ import annotations

import numpy as np
import pytest
from soclab.common.clock import DT
from soclab.common.errors import BadInput
from soclab.levels.engine import Engine
from soclab.levels.registry import load_level
from soclab.levels.study import END_OF_TRIAL
from soclab.model import judgement as J
from soclab.model.agent import SoCAgent, rating_from_judgement
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate


def _agent_traces(r, i: int) -> dict[str, np.ndarray]:
    """The agent's own view, rebuilt from recorded traces: LL/HL SoC, registered events."""
    n = int(r.ticks[i])
    susp = r.frames["suspended"][:n, i].astype(bool)
    # the agent registers a crash when it sees suspension switch on: one tick later
    seen = np.concatenate([[False], susp[:-1]])
    before = np.concatenate([[False, False], susp[:-2]])
    crash = seen & ~before
    switch = np.zeros(n, dtype=bool)
    for ev in r.selections[i][1:]:
        switch[ev["tick"] - 1] = True
    return {
        "ll": r.traces["ll_soc"][:n, i],
        "hl": r.traces["hl_soc"][:n, i],
        "crash": crash,
        "switch": switch,
    }


def test_the_answer_is_the_peak_end_judgement_of_the_models_own_traces():
    lv = load_level("d")
    r = simulate(
        lv, ModelParams.full(k=0.2, threshold=0.5), [0, 1, 2, 3],
        record_internals=True, record_frames=True,
    )  # fmt: skip
    checked = 0
    for i in range(4):
        tr = _agent_traces(r, i)
        prev = 0
        for p in r.probes[i]:
            end = p["tick"]
            start = 0 if p["scope"] == "trial" else prev
            args = [tr[k][None, :end] for k in ("ll", "hl", "crash", "switch")]
            j = J.judge(*args, np.array([start]), np.array([end]), form=J.DEFAULT_FORM, dt=DT)
            assert p["judgement"] == pytest.approx(float(j[0]), abs=1e-12)
            assert p["rating"] == rating_from_judgement(np.array(j), "1-7")[0]
            assert p["judgement"] == pytest.approx(0.5 * p["worst"] + 0.5 * p["final"])
            prev = end
            checked += 1
    assert checked >= 4


def test_a_crash_lowers_the_answer_long_after_it_while_the_snapshot_forgot_it():
    """A snapshot answer moves ~0.01 points for a crash that passed before the probe came.

    Level d at K = 0.3, a paper value, where some of the 12 runs crash and some do not
    (measured: 9 crash; judgement 0.15 lower after a crash, HL SoC at the probe 0.01).
    """
    lv = load_level("d")
    seeds = list(range(12))
    r = simulate(lv, ModelParams.full(k=0.3, threshold=0.5), seeds, record_frames=True)
    crashed = r.crashes > 0
    assert crashed.any() and (~crashed).any()
    j = np.array([r.probes[i][-1]["judgement"] for i in range(len(seeds))])
    assert j[crashed].mean() < j[~crashed].mean() - 0.1
    # the HL/LL SoC at the probe tick alone does not separate them that much
    snap = np.array([r.probes[i][-1]["hl_soc"] for i in range(len(seeds))])
    assert abs(snap[crashed].mean() - snap[~crashed].mean()) < 0.1


def test_periods_run_since_the_previous_probe_and_a_trial_question_covers_the_trial():
    lv = load_level("d")
    eng = Engine(lv, 1)
    obs = eng.reset([5])
    agent = SoCAgent(lv, ModelParams.full(k=0.5, threshold=0.5), [5])
    agent.reset(obs)
    for t in range(300):
        obs_u = agent.act(obs)
        eng.step(obs_u)
        obs = eng.observe()
        if t == 120:
            agent._crash[60, 0] = True  # a crash the model registered at tick 60
            first = agent.answer_probe("1-7")
    assert first["judgement"][0] <= 0.5 * 0.0 + 0.5 * 1.0 + 1e-12  # worst moment: no control
    later = agent.answer_probe("1-7")  # since the last probe: the crash is not in it
    whole = agent.answer_probe("1-7", scope="trial")  # the whole trial: it is
    assert later["judgement"][0] > whole["judgement"][0]
    assert whole["worst"][0] == 0.0
    with pytest.raises(BadInput, match="probe scope"):
        agent.answer_probe("1-7", scope="level")


def test_a_baseline_judges_its_ll_soc_and_batches_answer_as_alone():
    lv = load_level("e")
    params = [ModelParams.baseline(), ModelParams.full(k=0.3, threshold=0.6)]
    both = simulate(lv, params, [7, 8])
    for i in range(2):
        alone = simulate(lv, params[i], [7 + i])
        assert both.probes[i] == alone.probes[0]
    assert both.probes[0][-1]["hl_soc"] is None and 0 <= both.probes[0][-1]["judgement"] <= 1


def test_a_time_limit_still_gets_the_end_of_trial_question():
    from soclab.levels.study import expand, load_study

    trials = [t for t in expand(load_study("factorial"), "P001") if t.base_level.startswith("a")]
    lv = trials[0].level
    names = [p.name for p in lv.probes]
    assert END_OF_TRIAL in names
    from soclab.levels.format import parse_level

    table = dict(trials[0].table)
    table["level"] = {**table["level"], "time_limit": 2.0}
    short = parse_level(table, "short")
    r = simulate(short, ModelParams.full(), [trials[0].seed])
    assert r.ticks[0] == round(2.0 / DT)
    asked = r.probes[0]
    assert [p["name"] for p in asked] == [END_OF_TRIAL]
    assert asked[0]["tick"] == r.ticks[0] and asked[0]["scope"] == "trial"
    kinds = [e["kind"] for e in r.events[0]]
    assert kinds.count("probe_judgement") == 1
