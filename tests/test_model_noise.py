"""Model noise: validation, the switch that turns every random element off, seeds, motor
timing, and what the CCL threshold changes in observable behaviour under noise."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.analysis.measures import strategy_changes_batch
from soclab.common.clock import DT
from soclab.common.errors import BadInput
from soclab.levels.registry import load_level, paper_levels
from soclab.model.params import NOISE_OFF, ModelParams
from soclab.model.simulation import simulate


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"perception_noise": -1.0}, "'perception_noise': must be >= 0, got -1"),
        ({"perception_noise": float("inf")}, "'perception_noise': must be finite, got inf"),
        ({"motor_delay_ticks": -1}, "'motor_delay_ticks': must be >= 0, got -1"),
        ({"motor_delay_ticks": 2.5}, "'motor_delay_ticks': expected a whole number, got 2.5"),
        ({"motor_jitter": 1.5}, "'motor_jitter': must lie in \\[0, 1\\], got 1.5"),
        ({"motor_jitter": 0.5, "motor_delay_ticks": 0}, "'motor_jitter': .*motor_delay_ticks >= 1"),
    ],
)
def test_bad_noise_parameters_raise_one_line_badinput(kw: dict, match: str) -> None:
    with pytest.raises(BadInput, match=match) as exc:
        ModelParams.full(**kw)
    assert "\n" not in str(exc.value)


def test_noise_parameters_are_shared_by_a_batch() -> None:
    p = ModelParams.full()
    assert p.noisy and not p.without_noise().noisy
    assert p.without_noise() == p.replace(**NOISE_OFF)
    with pytest.raises(BadInput, match="may differ only"):
        simulate(load_level("a"), [p, p.without_noise()], [1, 2], max_ticks=5)


@pytest.mark.slow
def test_without_noise_switches_every_random_element_off() -> None:
    """Noise off = a deterministic model: perception, motor delay and jitter and the CCL's
    retrieval noise are 0, and two seeds give the same run on every paper level whose
    disturbance is not drawn from the seed (all but c)."""
    p = ModelParams.full(k=0.5, threshold=0.5).without_noise()
    assert p.retrieval_noise == 0.0 and not p.noisy
    assert ModelParams.full().replace(retrieval_noise=0.0).noisy  # the others are noise too
    assert not ModelParams.full().replace(**NOISE_OFF).noisy
    for lv in paper_levels():
        if lv.id == "c_cone_stochastic":
            continue
        # the full model on seeds 3-5, then the baseline on them, in one batch (a run does
        # not depend on its batch): the runs of each model must be alike
        both = [p] * 3 + [ModelParams.baseline().without_noise()] * 3
        r = simulate(lv, both, [3, 4, 5] * 2, record_frames=True)
        for first in (0, 3):
            for i in (first + 1, first + 2):
                np.testing.assert_array_equal(r.frames["x"][:, first], r.frames["x"][:, i], lv.id)
                assert [(e["tick"], e["strategy"]) for e in r.selections[first]] == [
                    (e["tick"], e["strategy"]) for e in r.selections[i]
                ]


def test_retrieval_noise_alone_makes_runs_differ() -> None:
    """The CCL's retrieval noise is a random element of its own: with only it on, the
    order of near-equal strategies (Oa 0.9 / aO 0.85 in level d) varies with the seed."""
    lv = load_level("d")
    p = ModelParams.full(k=0.7).without_noise().replace(retrieval_noise=0.05)
    r = simulate(lv, p, list(range(12)))
    first = {tuple(s["strategy"] for s in sel[:3]) for sel in r.selections}
    assert len(first) > 1


def test_noise_makes_seeds_differ_on_a_deterministic_level() -> None:
    lv = load_level("b_obstacles_left_center")  # no seed-dependent disturbance
    seeds = list(range(8))
    p = ModelParams.full(k=0.5, threshold=0.5)
    off = simulate(lv, p.without_noise(), seeds, record_frames=True)
    on = simulate(lv, p, seeds, record_frames=True)
    distinct_off = {off.frames["input"][:, i].tobytes() for i in seeds}
    distinct_on = {on.frames["input"][:, i].tobytes() for i in seeds}
    assert len(distinct_on) == len(seeds) > len(distinct_off)
    again = simulate(lv, p, seeds, record_frames=True)  # and is still deterministic
    np.testing.assert_array_equal(on.frames["input"], again.frames["input"])


def test_perception_noise_has_the_given_sigma() -> None:
    lv = load_level("a")
    p = ModelParams.baseline(perception_noise=2.0, motor_delay_ticks=0, motor_jitter=0.0)
    from soclab.levels.engine import Engine
    from soclab.model.agent import SoCAgent

    eng = Engine(lv, 1)
    obs = eng.reset([3])
    agent = SoCAgent(lv, p, [3])
    agent.reset(obs)
    err = []
    for _ in range(1200):
        u = agent.act(obs)
        err.append(agent.scl.perceived_x[0] - obs.x[0])
        eng.step(u)
        obs = eng.observe()
    err = np.array(err)
    assert abs(err.mean()) < 0.2 and abs(err.std() - 2.0) < 0.15


def test_motor_delay_and_jitter_shift_key_changes() -> None:
    lv = load_level("c_cone_stochastic")
    seeds = list(range(4))
    fixed = simulate(
        lv, ModelParams.full(motor_jitter=0.0, perception_noise=0.0), seeds, record_internals=True
    )
    cmd, key = fixed.traces["motor_command"], fixed.traces["input"]
    np.testing.assert_array_equal(key[3:], cmd[:-3])  # 50 ms later, exactly
    assert not key[:3].any()
    # jitter, on isolated key changes: drive the motor stage with a command that changes
    # every 10 ticks (the model's own commands change too often to isolate them)
    from soclab.model.agent import agent_seed
    from soclab.model.scl import SCL

    n, T = 8, 3000
    scl = SCL([ModelParams.full()] * n, DT, lv.steer_speed, [agent_seed(s) for s in range(n)])
    scl.reset(np.full(n, 400.0))
    pattern = np.array([1, 0, -1, 0])
    cmd = np.stack([np.full(n, pattern[(t // 10) % 4]) for t in range(T)])
    key = np.empty_like(cmd)
    for t in range(T):
        key[t] = scl._execute(cmd[t], np.zeros(n))[0]
        scl.t += 1
    shifts = {-1: 0, 0: 0, 1: 0}
    for i in range(n):
        c, k = cmd[:, i], key[:, i]
        for t in np.flatnonzero(np.diff(c) != 0) + 1:  # ticks where the command changed
            if t + 5 >= T:
                continue
            lands = [d for d in (2, 3, 4) if k[t + d] == c[t] and k[t + d - 1] != c[t]]
            assert len(lands) == 1, "an isolated key change lands 2, 3 or 4 ticks later"
            shifts[lands[0] - 3] += 1
    total = sum(shifts.values())
    assert total > 1000
    # ACT-R's :randomize-time 3 on 50 ms: a quarter early, a quarter late
    assert abs(shifts[-1] / total - 0.25) < 0.05 and abs(shifts[1] / total - 0.25) < 0.05


def _paper_grid(
    params: list[ModelParams], n_seeds: int = 20, step_s: float = 0.01
) -> dict[str, np.ndarray]:
    """Crashes, strategy changes (input measure, steps of ``step_s``) and the model's own
    selections per run, for each parameter set."""
    out = {"crashes": [], "changes": [], "selections": []}
    for li, lv in enumerate(paper_levels()):
        seeds = [
            int(np.random.SeedSequence(99, spawn_key=(li, s)).generate_state(1)[0])
            for s in range(n_seeds)
        ]
        r = simulate(
            lv, [p for p in params for _ in seeds], seeds * len(params), record_internals=True
        )
        times = strategy_changes_batch(r.traces["input"].T, step_s=step_s, lengths=r.ticks, t0=DT)
        out["crashes"].append(r.crashes.reshape(len(params), n_seeds))
        out["selections"].append(r.strategy_selections.reshape(len(params), n_seeds))
        out["changes"].append(np.array([t.size for t in times]).reshape(len(params), n_seeds))
    return {k: np.concatenate(v, axis=1) for k, v in out.items()}


@pytest.mark.slow
def test_threshold_changes_observable_behaviour_under_noise() -> None:
    """With noise a higher CCL threshold gives more selections and more crashes (20 seeds
    x 6 paper levels, K = 0.5, thresholds 0.3 vs 0.7). Measured: selections 5.95 vs
    10.23 per run, crashes 0.108 vs 0.167; strategy changes in the input 3.46 vs 3.37 at
    the authors' 10 ms steps and 0.53 vs 0.63 at 50 ms: the extra selections change the
    goal, rarely the direction of a held key."""
    g = _paper_grid(
        [ModelParams.full(k=0.5, threshold=0.3), ModelParams.full(k=0.5, threshold=0.7)],
    )
    sel_lo, sel_hi = g["selections"].mean(axis=1)
    assert sel_hi > 1.5 * sel_lo, (sel_lo, sel_hi)
    c_lo, c_hi = g["crashes"].mean(axis=1)
    assert c_hi > c_lo, (c_lo, c_hi)
