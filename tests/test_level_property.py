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
