"""Sensorimotor noise: validation, noise 0 == the noise-free model, seeds, motor timing,
and what K and the CCL threshold now change in observable behaviour."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from soclab.analysis.measures import strategy_changes_batch
from soclab.common.errors import BadInput
from soclab.levels.engine import DT
from soclab.levels.registry import load_level, paper_levels
from soclab.model.agent import simulate
from soclab.model.params import NOISE_OFF, ModelParams

#: sha256 (16 hex) of the int8 input trace + the (tick, strategy) selections of seed 7 on
#: each paper level, recorded with the noise-free model before noise existed (commit 58b31e4).
NOISE_FREE_REFERENCE = {
    ("a_cone_marked_light", "full_k50_t50"): "6766eae2330bb471",
    ("a_cone_marked_light", "full_k30_t70"): "055d517c0a97b32f",
    ("a_cone_marked_light", "baseline"): "aefe54876309fd47",
    ("b_obstacles_left_center", "full_k50_t50"): "b6dcbd9c3fe0aac4",
    ("b_obstacles_left_center", "full_k30_t70"): "b6dcbd9c3fe0aac4",
    ("b_obstacles_left_center", "baseline"): "163c6b3658012038",
    ("c_cone_stochastic", "full_k50_t50"): "a13162ff345d9d8e",
    ("c_cone_stochastic", "full_k30_t70"): "573219c9b686cd9f",
    ("c_cone_stochastic", "baseline"): "490ffc4ef1554407",
    ("d_unmarked_medium_long", "full_k50_t50"): "0a912d6b893beb5f",
    ("d_unmarked_medium_long", "full_k30_t70"): "1526e677a36ece66",
    ("d_unmarked_medium_long", "baseline"): "ac38ae4708b8b4aa",
    ("e_unmarked_medium_short", "full_k50_t50"): "b7a065742f16a2e8",
    ("e_unmarked_medium_short", "full_k30_t70"): "ed78fb7cd57dd9dc",
    ("e_unmarked_medium_short", "baseline"): "66e12a95ce8c6447",
    ("f_unmarked_light_long", "full_k50_t50"): "9a86efde84dbebee",
    ("f_unmarked_light_long", "full_k30_t70"): "b5d2954dd7944446",
    ("f_unmarked_light_long", "baseline"): "caa223b499126d72",
}
PARAMS = {
    "full_k50_t50": ModelParams.full(k=0.5, threshold=0.5),
    "full_k30_t70": ModelParams.full(k=0.3, threshold=0.7),
    "baseline": ModelParams.baseline(),
}


def run_hash(result, i: int = 0) -> str:
    u = result.frames["action"][:, i].astype(np.int8)
    sel = [(e["tick"], e["strategy"]) for e in result.selections[i]]
    return hashlib.sha256(u.tobytes() + json.dumps(sel).encode()).hexdigest()[:16]


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"perception_noise": -1.0}, "'perception_noise': must be >= 0, got -1.0"),
        ({"perception_noise": float("inf")}, "'perception_noise': must be a finite number"),
        ({"motor_delay_ticks": -1}, "'motor_delay_ticks': must be a whole number >= 0"),
        ({"motor_delay_ticks": 2.5}, "'motor_delay_ticks': must be a whole number"),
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


def test_noise_off_reproduces_the_noise_free_model() -> None:
    """All noise 0 gives the runs of the model before noise existed, on every paper level."""
    for lv in paper_levels():
        for name, p in PARAMS.items():
            r = simulate(lv, p.without_noise(), [7], record_frames=True)
            assert run_hash(r) == NOISE_FREE_REFERENCE[(lv.id, name)], (lv.id, name)


def test_noise_makes_seeds_differ_on_a_deterministic_level() -> None:
    lv = load_level("b_obstacles_left_center")  # no seed-dependent disturbance
    seeds = list(range(8))
    p = ModelParams.full(k=0.5, threshold=0.5)
    off = simulate(lv, p.without_noise(), seeds, record_frames=True)
    on = simulate(lv, p, seeds, record_frames=True)
    distinct_off = {off.frames["action"][:, i].tobytes() for i in seeds}
    distinct_on = {on.frames["action"][:, i].tobytes() for i in seeds}
    assert len(distinct_on) == len(seeds) > len(distinct_off)
    again = simulate(lv, p, seeds, record_frames=True)  # and is still deterministic
    np.testing.assert_array_equal(on.frames["action"], again.frames["action"])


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
    r = simulate(lv, ModelParams.full(), seeds, record_internals=True)
    cmd, key = r.traces["motor_command"], r.traces["input"]
    shifts = {-1: 0, 0: 0, 1: 0}
    for i in seeds:
        c, k = cmd[:, i], key[:, i]
        changes = np.flatnonzero(np.diff(c) != 0) + 1  # ticks where the command changed
        # a change with no other change within 3 ticks lands once, 2-4 ticks later
        for t in changes:
            near = changes[(np.abs(changes - t) <= 3) & (changes != t)]
            if near.size or t + 5 >= k.size:
                continue
            lands = [d for d in (2, 3, 4) if k[t + d] == c[t] and k[t + d - 1] != c[t]]
            assert len(lands) == 1, "an isolated key change lands 2, 3 or 4 ticks later"
            shifts[lands[0] - 3] += 1
    n = sum(shifts.values())
    assert n > 100
    # ACT-R's :randomize-time 3 on 50 ms: a quarter early, a quarter late
    assert abs(shifts[-1] / n - 0.25) < 0.07 and abs(shifts[1] / n - 0.25) < 0.07


def _paper_grid(params: list[ModelParams], n_seeds: int = 20) -> dict[str, np.ndarray]:
    """Crashes and strategy changes (input measure) per run, for each parameter set."""
    out = {"crashes": [], "changes": []}
    for li, lv in enumerate(paper_levels()):
        seeds = [
            int(np.random.SeedSequence(99, spawn_key=(li, s)).generate_state(1)[0])
            for s in range(n_seeds)
        ]
        r = simulate(
            lv, [p for p in params for _ in seeds], seeds * len(params), record_internals=True
        )
        times = strategy_changes_batch(r.traces["input"].T, lengths=r.ticks, t0=DT)
        out["crashes"].append(r.crashes.reshape(len(params), n_seeds))
        out["changes"].append(np.array([t.size for t in times]).reshape(len(params), n_seeds))
    return {k: np.concatenate(v, axis=1) for k, v in out.items()}


@pytest.mark.slow
def test_threshold_changes_observable_behaviour_under_noise() -> None:
    """With noise a higher CCL threshold gives more strategy changes and more crashes
    (20 seeds x 6 paper levels; measured 1.9 vs 2.4 changes and more crashes per run,
    with the eq. 6 kernel including the agent's sensory noise, NOTES item 32).
    Without noise the threshold hardly shows in the input (1.9 changes either way)."""
    g = _paper_grid(
        [ModelParams.full(k=0.5, threshold=0.3), ModelParams.full(k=0.5, threshold=0.7)]
    )
    lo, hi = g["changes"].mean(axis=1)
    assert hi - lo > 0.25, (lo, hi)
    c_lo, c_hi = g["crashes"].mean(axis=1)
    assert c_hi > c_lo, (c_lo, c_hi)
