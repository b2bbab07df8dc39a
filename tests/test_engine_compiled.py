"""The compiled engine step equals the numpy reference, bit for bit, tick for tick.

On the six paper levels, as they are and with input noise (deterministic segments and a
stochastic modifier), a batch of ships under random keys is stepped by both
implementations; every field of every step result and observation must be equal in value
and dtype. Random keys crash ships often, so the crash, suspension and reset paths are
compared too; one ship is stopped early (a finished ship stands still), and the batch
is stepped to the end (termination) and, on a level with a short time limit, to
truncation.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from soclab.common.errors import BadInput
from soclab.common.kernels import ENV, use_compiled
from soclab.levels.engine import Engine
from soclab.levels.registry import load_level

from tests.cases import paper_level_cases


def with_input_noise(level):
    """The level with input noise on: segments of steering factors and an AR(1) modifier."""
    segs = np.array([[0.0, 1.0], [level.length * 0.3, 0.6], [level.length * 0.6, 1.4]])
    return dataclasses.replace(
        level, input_noise_enabled=True, input_noise=segs, input_noise_sd=0.3, input_noise_tau=0.2
    )


def assert_same(a, b, where: str) -> None:
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        assert np.asarray(va).dtype == np.asarray(vb).dtype, (where, f.name)
        assert np.array_equal(va, vb), (where, f.name, va, vb)


def step_both(level, n: int, seed: int) -> tuple[int, np.ndarray]:
    ref, fast = Engine(level, n, compiled=False), Engine(level, n, compiled=True)
    seeds = list(range(seed, seed + n))
    assert_same(ref.reset(seeds), fast.reset(seeds), "reset")
    keys = np.random.Generator(np.random.PCG64(seed)).integers(-1, 2, size=(4000, n))
    t = 0
    while not ref.done.all():
        if t == 200:  # one ship stops early: the masks of finished ships are compared too
            ref.done[0] = fast.done[0] = True
        assert_same(ref.step(keys[t]), fast.step(keys[t]), f"step {t}")
        assert_same(ref.observe(), fast.observe(), f"observe {t}")
        t += 1
    assert fast.done.all() and np.array_equal(ref.crashes, fast.crashes)
    return t, ref.crashes


# quick subset: obstacles noise-free, the stochastic drift with input noise
@pytest.mark.parametrize(
    ("level_id", "noise"),
    paper_level_cases({("b", False), ("c", True)}, ("noise-free", "input-noise")),
)
def test_compiled_step_equals_the_numpy_step(level_id, noise):
    level = load_level(level_id)
    if noise:
        level = with_input_noise(level)
    ticks, crashes = step_both(level, 5, seed=3)
    assert ticks * level.descent_speed / 60 >= level.length - level.start_y
    assert crashes.sum() > 0  # random keys crash: the crash path was compared


def test_compiled_step_equals_the_numpy_step_to_a_time_limit():
    level = dataclasses.replace(load_level("b"), time_limit=5.0)
    ticks, _ = step_both(level, 3, seed=9)
    assert ticks == 300


def test_compiled_step_refuses_bad_keys_and_changes_nothing():
    e = Engine(load_level("a"), 2, compiled=True)
    e.reset([0, 1])
    with pytest.raises(ValueError, match="action must be"):
        e.step([0, 2])
    with pytest.raises(ValueError, match="action must be"):
        e.step([0, 1, 1])
    assert e.tick == 0 and np.array_equal(e.crashes, [0, 0])


def test_kernels_are_chosen_by_flag_or_environment(monkeypatch):
    monkeypatch.setenv(ENV, "numpy")
    assert not use_compiled() and not Engine(load_level("a")).compiled
    assert use_compiled(True)
    monkeypatch.setenv(ENV, "compiled")
    assert use_compiled() and not use_compiled(False)
    monkeypatch.setenv(ENV, "fast")
    with pytest.raises(BadInput, match="SOCLAB_KERNELS: must be 'compiled' or 'numpy', got 'fast'"):
        use_compiled()


def test_warm_up_loads_the_kernels_before_any_run():
    """The app's warm-up leaves the step and observation kernels loaded, in a fresh process
    where no engine has stepped yet (so the first recorded tick follows a run's start)."""
    import subprocess
    import sys

    code = (
        "import soclab.levels.engine_kernels as k\n"
        "from soclab.levels.engine import warm_up\n"
        "from soclab.levels.registry import load_level\n"
        "assert not k.step_ships.overloads and not k.observe_ships.overloads\n"
        "warm_up(load_level('a'))\n"
        "assert k.step_ships.overloads and k.observe_ships.overloads\n"
    )
    env = {k: v for k, v in os.environ.items() if k != ENV}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
