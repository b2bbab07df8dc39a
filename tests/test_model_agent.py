"""The batched agent: parameters, determinism, batch invariance, crashes, probes."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.common.errors import BadInput
from soclab.levels.engine import Engine
from soclab.levels.registry import load_level, paper_levels
from soclab.model.agent import SoCAgent, agent_seed
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"k": 1.5}, "'k': must lie in \\[0, 1\\], got 1.5"),
        ({"k": -0.1}, "'k'"),
        ({"threshold": 2}, "'threshold': must lie in \\[0, 1\\]"),
        ({"threshold": float("nan")}, "'threshold': must be finite, got nan"),
        ({"k": "0.5"}, "'k': expected a number, got '0.5'"),
    ],
)
def test_bad_parameters_raise_one_line_badinput(kw: dict, match: str) -> None:
    args = {"k": 0.5, "threshold": 0.5} | kw
    with pytest.raises(BadInput, match=match) as exc:
        ModelParams.full(**args)
    assert "\n" not in str(exc.value)


def test_parameter_variants() -> None:
    b = ModelParams.baseline()
    assert b.dynamic_k and not b.uses_ccl and b.threshold is None
    f = ModelParams.full(k=0.3, threshold=0.7)
    assert f.k == 0.3 and f.threshold == 0.7 and f.uses_ccl
    with pytest.raises(BadInput, match="window_ticks"):
        ModelParams.full(window_ticks=0)
    with pytest.raises(BadInput, match="may differ only"):
        SoCAgent(load_level("a"), [f, f.replace(approach_s=0.5)], [1, 2])


def test_agent_stream_is_distinct_from_engine_stream() -> None:
    ss = np.random.SeedSequence(5)
    a = agent_seed(5)
    assert a.spawn_key != ss.spawn(1)[0].spawn_key
    assert agent_seed(5).generate_state(4).tolist() == a.generate_state(4).tolist()


def _run(level, params, seeds):
    return simulate(level, params, seeds, record_internals=True, record_frames=True)


def test_deterministic_for_the_same_seeds() -> None:
    lv = load_level("c")
    a = _run(lv, ModelParams.full(k=0.5, threshold=0.7), [11, 12])
    b = _run(lv, ModelParams.full(k=0.5, threshold=0.7), [11, 12])
    for key in a.frames:
        np.testing.assert_array_equal(a.frames[key], b.frames[key])
    for key in a.traces:
        np.testing.assert_array_equal(a.traces[key], b.traces[key])
    c = _run(lv, ModelParams.full(k=0.5, threshold=0.7), [13])
    assert not np.array_equal(a.frames["x"][:, 0], c.frames["x"][:, 0])


def _assert_same_agent(small, i_small, big, i_big) -> None:
    for key in small.frames:
        np.testing.assert_array_equal(small.frames[key][:, i_small], big.frames[key][:, i_big], key)
    for key in small.traces:
        np.testing.assert_array_equal(small.traces[key][:, i_small], big.traces[key][:, i_big], key)
    assert small.events[i_small] == big.events[i_big]


def test_batch_invariance_small() -> None:
    """An agent's run does not depend on the batch: alone == among mixed others."""
    lv = load_level("c")
    full = ModelParams.full(k=0.3, threshold=0.7)
    seeds = list(range(40, 77))
    params = [full if i % 3 else ModelParams.baseline() for i in range(len(seeds))]
    big = _run(lv, params, seeds)
    for i in (1, 3, 20):
        alone = _run(lv, params[i], [seeds[i]])
        _assert_same_agent(alone, 0, big, i)


def test_batch_invariance_1_vs_200() -> None:
    """Alone == in a batch of 200: every one of the nine K x threshold pairs many times
    over and a baseline among them (no code path depends on the batch size)."""
    lv = load_level("c")
    n = 200
    seeds = list(range(n))
    params = [
        ModelParams.full(k=(0.3, 0.5, 0.7)[i % 3], threshold=(0.3, 0.5, 0.7)[i // 3 % 3])
        for i in range(n)
    ]
    params[100] = ModelParams.baseline()
    big = _run(lv, params, seeds)
    for i in (0, 123, 100, n - 1):
        _assert_same_agent(_run(lv, params[i], [seeds[i]]), 0, big, i)


def never_steer_crashes(level, seeds) -> int:
    eng = Engine(level, len(seeds))
    eng.reset(seeds)
    u = np.zeros(len(seeds), dtype=np.int64)
    while not eng.done.all():
        eng.step(u)
    return int(eng.crashes.sum())


def test_full_model_crashes_less_than_never_steering() -> None:
    seeds = list(range(5))
    model, passive = 0, 0
    for lv in paper_levels():
        model += int(simulate(lv, ModelParams.full(k=0.5, threshold=0.5), seeds).crashes.sum())
        passive += never_steer_crashes(lv, seeds)
    assert passive > 0
    assert model < passive


def test_probe_answers_on_both_scales() -> None:
    lv = load_level("a")
    r = simulate(lv, ModelParams.full(k=0.5, threshold=0.5), [0, 1], probe_scale="1-7")
    for runs in r.probes:
        assert len(runs) == len(lv.probes) == 1
        p = runs[0]
        # the default mapping of the retrospective judgement (tests/test_probe_judgement.py)
        assert p["rating"] == np.floor(1 + 6 * p["judgement"] + 0.5)
        assert 1 <= p["rating"] <= 7
    eng = Engine(lv, 1)
    obs = eng.reset([0])
    agent = SoCAgent(lv, ModelParams.baseline(), [0])
    agent.reset(obs)
    agent.act(obs)
    ans = agent.answer_probe("0-100")
    assert ans["rating"][0] == pytest.approx(100 * ans["judgement"][0])
    assert np.isnan(ans["hl_soc"][0])
    with pytest.raises(BadInput, match="probe scale"):
        agent.answer_probe("1-5")


def test_internals_and_summary_shapes() -> None:
    lv = load_level("b")
    r = simulate(lv, [ModelParams.baseline(), ModelParams.full()], [0, 1], record_internals=True)
    T = r.traces["ll_soc"].shape[0]
    for key in (
        "ll_soc",
        "hl_soc",
        "k",
        "f",
        "pi",
        "drift_estimate",
        "goal_x",
        "strategy",
        "field_size",
    ):
        assert r.traces[key].shape == (T, 2), key
    assert np.all(np.isnan(r.traces["hl_soc"][:, 0]))
    assert np.all(r.traces["strategy"][:, 0] == -1)
    s = r.summary()
    assert s[0]["variant"] == "baseline" and s[0]["strategy_selections"] == 0
    assert s[1]["strategy_selections"] == len(s[1]["strategies"]) > 0
