"""An engine of several variants of one level moves every ship bit for bit as the engine
of its own level alone, with one compiled type signature for both.

The variants are the factorial study's trials of one base level (drift on/off × input
noise none/weak/strong), and the same trials given deterministic input-noise segments
of their own; ships are stepped under random keys (which crash often) to the end, and
every per-ship field of every step result and observation — x, y, crash, drift,
markers, … — is compared with each variant's own engine, compiled and numpy.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from soclab.analysis.fit.run_stats import task_level
from soclab.levels.engine import Engine
from soclab.levels.study import expand, load_study

#: fields a step result or observation shares over its ships
SHARED = ("tick", "t", "rows_dy")


def trials(base: str) -> list:
    """The factorial study's trial levels of ``base`` (participant B01), by id."""
    found = {
        t.level.id: task_level(t.level.id, t.level_toml())
        for t in expand(load_study("factorial"), "B01")
        if t.base_level == base
    }
    return [found[k] for k in sorted(found)]


def with_segments(level, i: int):
    """``level`` with deterministic input-noise segments of its own (none for i = 0)."""
    if i == 0:
        return dataclasses.replace(level, input_noise_enabled=False)
    segs = np.array([[0.0, 1.0], [level.length * 0.2 * i / 3, 0.5 + 0.2 * i], [level.length, 1.3]])
    return dataclasses.replace(level, input_noise_enabled=True, input_noise=segs[: 1 + i % 3])


def assert_parts_equal(joined, parts, edges, where: str) -> None:
    for f in dataclasses.fields(joined):
        whole = np.asarray(getattr(joined, f.name))
        for v, part in enumerate(parts):
            alone = np.asarray(getattr(part, f.name))
            mine = whole if f.name in SHARED else whole[edges[v] : edges[v + 1]]
            assert mine.dtype == alone.dtype, (where, v, f.name)
            assert np.array_equal(mine, alone), (where, v, f.name, mine, alone)


def step_variants(levels, sizes, compiled: bool) -> int:
    """Step the variant engine and each variant's own engine to the end; their crashes."""
    joined = Engine.of_variants(levels, sizes, compiled=compiled)
    alone = [Engine(lv, n, compiled=compiled) for lv, n in zip(levels, sizes, strict=True)]
    e = joined.edges
    seeds = list(range(100, 100 + joined.n))
    assert_parts_equal(
        joined.reset(seeds),
        [eng.reset(seeds[e[v] : e[v + 1]]) for v, eng in enumerate(alone)],
        e,
        "reset",
    )
    keys = np.random.Generator(np.random.PCG64(5)).integers(-1, 2, size=(6000, joined.n))
    t = 0
    while not joined.done.all():
        step = joined.step(keys[t])
        parts = [eng.step(keys[t, e[v] : e[v + 1]]) for v, eng in enumerate(alone)]
        assert_parts_equal(step, parts, e, f"step {t}")
        assert_parts_equal(joined.observe(), [eng.observe() for eng in alone], e, f"obs {t}")
        t += 1
    assert all(eng.done.all() for eng in alone)
    assert np.array_equal(joined.crashes, np.concatenate([eng.crashes for eng in alone]))
    return int(joined.crashes.sum())


@pytest.mark.parametrize(
    "compiled",
    [pytest.param(True, id="compiled"), pytest.param(False, id="numpy", marks=pytest.mark.slow)],
)
def test_variants_in_one_engine_move_as_alone(compiled):
    levels = trials("a_cone_marked_light")
    assert len(levels) == 6
    noise_free = [lv for lv in levels if lv.input_noise_sd == 0]
    noisy = [lv for lv in levels if lv.input_noise_sd > 0]
    assert noise_free and noisy and {len(lv.drift) > 0 for lv in levels} == {True, False}
    # noise-free trials, all trials (stochastic input noise) in unequal shares, and the
    # trials with deterministic segments of their own
    assert step_variants(noise_free, [2] * len(noise_free), compiled) > 0
    assert step_variants(levels, [1 + i % 3 for i in range(6)], compiled) > 0
    seg = [with_segments(lv, i) for i, lv in enumerate(levels)]
    assert step_variants(seg, [2] * 6, compiled) > 0


def test_single_and_variant_engines_compile_one_signature():
    levels = trials("d_unmarked_medium_long")
    for eng in (Engine(levels[0], 3), Engine.of_variants(levels, [2] * len(levels))):
        eng.reset(list(range(eng.n)))
        eng.step(np.ones(eng.n, dtype=np.int64))
        eng.observe()
    from soclab.levels import engine_kernels as kern

    assert len(kern.step_ships.signatures) == 1
    assert len(kern.observe_ships.signatures) == 1


def test_an_engine_refuses_levels_that_are_not_variants():
    a, b = trials("a_cone_marked_light")[0], trials("b_obstacles_left_center")[0]
    with pytest.raises(ValueError, match="differ only in drift and noise"):
        Engine.of_variants([a, b], [1, 1])
    with pytest.raises(ValueError, match="one size per level"):
        Engine.of_variants([a, a], [1])
    with pytest.raises(ValueError, match="n_ships must be >= 1"):
        Engine.of_variants([a, a], [1, 0])
