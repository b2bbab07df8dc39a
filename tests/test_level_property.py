"""Any level document either loads or raises one line of BadInput, never anything else.

hypothesis builds documents near the valid ones (a valid level with fields removed,
replaced by values of the wrong kind, NaN/inf, unknown keys, odd nesting) and from
scratch; the parser must turn each into a Level or a one-line BadInput naming the file,
which the command line prints with exit status 2 (`soclab levels check`, below).
"""

from __future__ import annotations

import contextlib
import io
import math

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from soclab.cli.main import main
from soclab.common.errors import BadInput
from soclab.levels.format import parse_level
from soclab.levels.level import Level

from tests.levelkit import level_table

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
keys = st.sampled_from(
    [
        "level",
        "ship",
        "walls",
        "drift",
        "obstacles",
        "probes",
        "input_noise",
        "id",
        "length",
        "left",
        "right",
        "x",
        "y",
        "r",
        "y0",
        "y1",
        "height",
        "kind",
        "direction",
        "strength",
        "marker",
        "markr",
        "enabled",
        "segments",
        "name",
        "hull_width",
        "descent_speed",
        "start_x",
        "start_y",
        "time_limit",
        "width",
        "fov",
        "zz",
    ]
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(keys, inner, max_size=4)),
    max_leaves=12,
)


def drift_entry() -> st.SearchStrategy[dict]:
    return st.fixed_dictionaries(
        {"y0": st.floats(-100, 2100), "y1": st.floats(-100, 2200)},
        optional={
            "kind": st.sampled_from(["uniform", "stochastic", "x"]),
            "direction": st.sampled_from(["left", "right", "up"]),
            "strength": st.one_of(st.floats(-10, 200), st.lists(st.floats(-10, 200), max_size=3)),
            "marker": st.sampled_from(["none", "yellow", "purple", "pink"]),
        },
    )


@st.composite
def near_valid(draw: st.DrawFn) -> dict:
    """A valid level, then a few edits of the kinds people make."""
    table = level_table(
        drift=draw(st.lists(drift_entry(), max_size=2)),
        obstacles=draw(
            st.lists(
                st.fixed_dictionaries(
                    {"x": st.floats(-50, 850), "y": st.floats(-50, 2050), "r": st.floats(-5, 60)}
                ),
                max_size=2,
            )
        ),
    )
    for _ in range(draw(st.integers(0, 3))):
        section = draw(st.sampled_from(sorted(table)))
        target = table[section]
        if isinstance(target, list):
            target = draw(st.sampled_from(target)) if target else table
        if isinstance(target, dict):
            key = draw(st.one_of(st.sampled_from(sorted(target) or ["zz"]), keys))
            if draw(st.booleans()) and key in target:
                del target[key]
            else:
                target[key] = draw(values)
    return table


def check(doc: object) -> BadInput | Level:
    try:
        level = parse_level(doc, "prop.toml")  # type: ignore[arg-type]
    except BadInput as exc:
        msg = str(exc)
        assert msg.startswith("prop.toml: ") and "\n" not in msg, msg
        return exc
    assert isinstance(level, Level) and len(level.content_hash) == 64
    assert all(math.isfinite(v) for v in level.canonical()["hull"])
    return level


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(near_valid())
def test_near_valid_documents_load_or_fail_in_one_line(doc):
    check(doc)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(keys, values, max_size=6))
def test_arbitrary_documents_load_or_fail_in_one_line(doc):
    check(doc)


@settings(max_examples=60, deadline=None)
@given(near_valid())
def test_levels_check_exits_0_or_2_with_one_line(tmp_path_factory, doc):
    """The command line's own path (soclab.cli.main.main), in process for speed."""
    # TOML has no null: the CLI sample keeps to what a file can hold
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return
    path = tmp_path_factory.mktemp("prop") / "level.toml"
    path.write_text(text)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["levels", "check", str(path)])
    assert code in (0, 2)
    if code == 2:
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"soclab: error: {path}: "), lines
    else:
        assert out.getvalue().startswith(f"{path}: ok")


# ------------------------------------------------ what levels check accepts, the engine plays
@st.composite
def extreme_levels(draw: st.DrawFn) -> dict:
    """Valid-looking levels with every value anywhere in its accepted range, edges included.

    Lengths and descent speeds keep each run to a few hundred ticks.
    """
    from soclab.levels.level import LIMITS

    def num(lo: float, hi: float) -> float:
        return draw(st.one_of(st.sampled_from([lo, hi]), st.floats(lo, hi)))

    width = num(200.0, LIMITS["width"])
    length = num(300.0, 3000.0)
    lx, rx = num(0.0, 0.4 * width), num(0.6 * width, width)
    mid = draw(st.floats(0.1, 0.9)) * length
    shift = draw(st.floats(-0.1, 0.1)) * width
    left = [[lx, 0.0], [min(max(lx + shift, 0.0), width), mid], [lx, length]]
    right = [[rx, 0.0], [min(max(rx + shift, 0.0), width), mid], [rx, length]]
    kind = draw(st.sampled_from(["uniform", "stochastic"]))
    s_hi = num(0.0, LIMITS["speed"])
    zone = {"y0": 0.2 * length, "y1": 0.8 * length, "kind": kind}
    if kind == "uniform":
        zone |= {"direction": draw(st.sampled_from(["left", "right"])), "strength": s_hi}
    else:
        seg = num(1.0, 200.0)
        zone |= {"strength": [0.0, s_hi], "segment_min": seg, "segment_max": seg * 2}
    table = {
        "level": {"id": "x", "length": length, "width": width},
        "ship": {
            "descent_speed": num(500.0, LIMITS["speed"]),
            "steer_speed": num(0.0, LIMITS["speed"]),
            "fov": num(1.0, LIMITS["fov"]),
            "view_above": num(0.0, LIMITS["fov"]),
            "start_x": (lx + rx) / 2,
            "start_y": num(0.0, 0.1 * length),
            "hull_width": num(1.0, 60.0),
            "hull_height": num(1.0, LIMITS["hull"]),
            "suspend_after_crash": num(0.0, LIMITS["length"]),
        },
        "walls": {"left": left, "right": right},
        "drift": [zone],
        "input_noise": {
            "sd": num(0.0, LIMITS["noise_sd"]),
            "tau": num(0.0, LIMITS["noise_tau"]),
            "segments": [[0.0, num(0.0, LIMITS["noise_factor"])]],
            "enabled": True,
        },
        "obstacles": [
            {"x": draw(st.floats(lx, rx)), "y": draw(st.floats(0.0, length)), "r": num(1.0, 80.0)}
            for _ in range(draw(st.integers(0, 3)))
        ],
        "probes": [{"y": draw(st.floats(0.1 * length, length))}],
    }
    if draw(st.booleans()):
        table["level"]["time_limit"] = num(1.0, 5.0)
    return table


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(extreme_levels(), st.integers(0, 2**32 - 1))
def test_every_accepted_level_runs_to_its_end_without_nan(doc, seed):
    """Whatever `levels check` accepts, the engine plays to the end, finite at every tick."""
    import numpy as np
    from soclab.common.clock import DT
    from soclab.levels.engine import Engine

    try:
        level = parse_level(doc, "extreme.toml")
    except BadInput:
        return
    eng = Engine(level, n_ships=2)
    obs = eng.reset([seed, seed + 1])
    rng = np.random.default_rng(seed)
    limit = int(np.ceil(level.time_limit / DT)) + 1
    for _ in range(limit):
        res = eng.step(rng.integers(-1, 2, size=2))
        for arr in (res.x, res.y, res.drift):
            assert np.all(np.isfinite(arr)), (arr, level.canonical())
        if eng.done.all():
            break
    obs = eng.observe()
    for arr in (obs.wall_left, obs.wall_right, obs.obstacles):
        assert np.all(np.isfinite(arr))
    assert eng.done.all(), "a run neither terminated nor was truncated at its time limit"
