"""The level format: validation messages name file, field and value; the hash identifies content."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from soclab.common.errors import BadInput
from soclab.levels.format import load_level_file, parse_level
from soclab.levels.registry import PAPER_LEVELS, bundled_levels, load_level

from tests.clirun import soclab_here
from tests.levelkit import level_table, make_level

REPO = Path(__file__).resolve().parents[1]


def test_annotated_example_is_valid_and_uses_every_section():
    level = load_level_file(REPO / "levels" / "example_annotated.toml")
    assert level.obstacles and level.probes and len(level.drift) == 2
    assert {z.kind for z in level.drift} == {"uniform", "stochastic"}
    assert level.input_noise.shape == (3, 2)


def test_bundled_paper_levels_and_aliases():
    levels = bundled_levels()
    assert list(levels)[:6] == list(PAPER_LEVELS)
    for alias, level_id in zip("abcdef", PAPER_LEVELS, strict=True):
        assert load_level(alias).id == level_id
        lv = load_level(level_id)
        assert 20 <= lv.duration <= 30, lv.duration
        # A straight lead-in of at least 2 s before anything happens.
        first = min([o.y - o.r - lv.fov for o in lv.obstacles] + [z.y0 for z in lv.drift])
        assert (first - lv.start_y) / lv.descent_speed >= 2.0


def test_paper_level_situations_match_their_design():
    a, b, c, d, e, f = (load_level(x) for x in "abcdef")
    assert a.drift[0].marker == "yellow" and a.drift[0].strength_min == 30
    assert c.drift[0].kind == "stochastic" and c.drift[0].marker == "purple"
    assert {o.x for o in b.obstacles if o.y == b.obstacles[0].y} == {300.0, 400.0}
    for lv, strength in ((d, 60), (e, 60), (f, 30)):
        zone = lv.drift[0]
        assert zone.marker is None and zone.strength_min == strength
    reaction = {
        k: (lv.obstacles[0].y - lv.obstacles[0].r - lv.fov - lv.drift[0].y0) / lv.descent_speed
        for k, lv in zip("def", (d, e, f), strict=True)
    }
    assert reaction["d"] >= 3 and reaction["f"] >= 3
    assert 0.8 <= reaction["e"] <= 1.2


def test_content_hash_ignores_comments_but_not_content(tmp_path):
    src = (REPO / "levels" / "bundled" / "b_obstacles_left_center.toml").read_text()
    p1 = tmp_path / "one.toml"
    p1.write_text("# a new comment\n" + src)
    p2 = tmp_path / "two.toml"
    p2.write_text(src.replace("x = 300\ny = 1500", "x = 301\ny = 1500"))
    base = load_level("b").content_hash
    assert load_level_file(p1).content_hash == base
    assert load_level_file(p2).content_hash != base


BAD_CASES = [
    # (sections, field named, value named)
    (
        {"drift": [{"y0": 500, "height": -20, "direction": "left", "strength": 30}]},
        "drift[0].height",
        "-20",
    ),
    (
        {
            "walls": {
                "left": [[250, 0], [450, 1000], [250, 2000]],
                "right": [[550, 0], [400, 1000], [550, 2000]],
            }
        },
        "walls.right",
        "y=1000",
    ),
    (
        {"drift": [{"y0": 500, "y1": 900, "direction": "left", "strength": 30, "marker": "blue"}]},
        "drift[0].marker",
        "'blue'",
    ),
    ({"obstacles": [{"x": 790, "y": 500, "r": 25}]}, "obstacles[0].x", "790"),
    ({"obstacles": [{"x": 400, "y": 500}]}, "obstacles[0].r", "missing"),
    (
        {"drift": [{"y0": 500, "y1": 900, "direction": "up", "strength": 30}]},
        "drift[0].direction",
        "'up'",
    ),
    ({"level": {"length": "long"}}, "level.length", "'long'"),
    ({"walls": {"left": [[250, 0], [250, 1500]]}}, "walls.left", "0..1500"),
    (
        {"drift": [{"y0": 500, "y1": 900, "kind": "stochastic", "strength": 30}]},
        "drift[0].strength",
        "30",
    ),
    (
        {
            "drift": [
                {"y0": 500, "y1": 900, "direction": "left", "strength": 30},
                {"y0": 800, "y1": 1000, "direction": "left", "strength": 30},
            ]
        },
        "drift[1].y0",
        "800",
    ),
]


BAD_CASES += [
    # unknown keys name the nearest known one
    (
        {"drift": [{"y0": 500, "y1": 900, "direction": "left", "strength": 30, "markr": "red"}]},
        "drift[0].markr",
        "did you mean 'marker'?",
    ),
    ({"shipp": {"fov": 300}}, "shipp", "did you mean 'ship'?"),
    ({"level": {"lenght": 2000}}, "level.lenght", "did you mean 'length'?"),
    # NaN and inf anywhere, wall points included, with the path of the number
    (
        {"walls": {"left": [[250, 0], [float("nan"), 2000]], "right": [[550, 0], [550, 2000]]}},
        "walls.left[1][0]",
        "nan",
    ),
    ({"obstacles": [{"x": 400, "y": float("inf"), "r": 20}]}, "obstacles[0].y", "inf"),
    (
        {"drift": [{"y0": 0, "y1": 90, "kind": "stochastic", "strength": [5, float("nan")]}]},
        "drift[0].strength",
        "nan",
    ),
    ({"input_noise": {"segments": [[0, float("-inf")]]}}, "input_noise.segments[0][1]", "-inf"),
    # a level that could never end (in any session) and a hull that cannot pass
    ({"ship": {"descent_speed": 0.5}}, "ship.descent_speed", "3880 s"),
    ({"level": {"time_limit": 1e7}}, "level.time_limit", "1e+07"),
    ({"ship": {"hull_width": 300}}, "ship.hull_width", "300 px"),
    (
        {
            "walls": {
                "left": [[250, 0], [250, 900], [395, 1000], [250, 1100], [250, 2000]],
                "right": [[550, 0], [550, 900], [405, 1000], [550, 1100], [550, 2000]],
            }
        },
        "ship.hull_width",
        "gap is 10 px at y=1000",
    ),
    ({"ship": {"start_x": True}}, "ship.start_x", "True"),
]


@pytest.mark.parametrize(("sections", "field", "value"), BAD_CASES)
def test_bad_levels_name_field_and_value(sections, field, value):
    with pytest.raises(BadInput) as info:
        parse_level(level_table(**sections), "bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: ")
    assert f"'{field}'" in msg and value in msg
    assert "\n" not in msg


def test_missing_field_is_named():
    table = level_table()
    del table["level"]["length"]
    with pytest.raises(BadInput, match=r"field 'level.length': missing"):
        parse_level(table, "x.toml")


def test_toml_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text('[level]\nid = "x"\nlength = = 3\n')
    with pytest.raises(BadInput, match=r"broken.toml: TOML syntax error.*line 3"):
        load_level_file(p)


def _soclab(*args: str) -> subprocess.CompletedProcess:
    return soclab_here(*args)


def test_levels_check_cli_exit_2_one_line_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[level]\nid = "bad"\nlength = 2000\n[walls]\nleft = [[250, 0], [250, 2000]]\nright = [[550, 0], [550, 2000]]\n'
        '[[drift]]\ny0 = 100\nheight = -5\ndirection = "left"\nstrength = 30\n'
    )
    proc = _soclab(
        "levels", "check", str(REPO / "levels/bundled/a_cone_marked_light.toml"), str(bad)
    )
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in proc.stderr
    assert str(bad) in err and "drift[0].height" in err and "-5" in err
    assert "a_cone_marked_light.toml: ok" in proc.stdout


def test_levels_check_cli_names_a_misspelled_key(tmp_path):
    bad = tmp_path / "typo.toml"
    bad.write_text(
        '[level]\nid = "typo"\nlength = 2000\n'
        "[walls]\nleft = [[250, 0], [250, 2000]]\nright = [[550, 0], [550, 2000]]\n"
        '[[drift]]\ny0 = 100\ny1 = 600\ndirection = "left"\nstrength = 30\nmarkr = "red"\n'
    )
    proc = _soclab("levels", "check", str(bad))
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        f"soclab: error: {bad}: field 'drift[0].markr': unknown field 'markr' "
        "(did you mean 'marker'?)"
    ]


def test_levels_list_cli_shows_paper_levels():
    proc = _soclab("levels", "list")
    assert proc.returncode == 0
    for level_id in PAPER_LEVELS:
        assert level_id in proc.stdout


def test_unknown_level_names_the_choices():
    with pytest.raises(BadInput, match=r"level 'zz'.*a_cone_marked_light \(a\)"):
        load_level("zz")


def test_make_level_helper_builds_valid_level():
    assert make_level().length == 2000
