"""Study files (levels/study.py): validation, expansion, seeds, orders, probes, overrides."""

from __future__ import annotations

import tomllib
from collections import Counter

import numpy as np
import pytest
from soclab.common.errors import BadInput
from soclab.experiment import plan
from soclab.levels.engine import Engine
from soclab.levels.format import parse_level
from soclab.levels.registry import PAPER_LEVELS, load_level
from soclab.levels.study import END_OF_TRIAL, expand, load_study, parse_study


def study(blocks, **extra):
    data = {"study": {"id": "t"}, "blocks": blocks, **extra}
    return parse_study(data, "t.toml")


def test_bundled_factorial_study_crosses_levels_drift_and_noise_with_one_rating_each():
    trials = expand(load_study("factorial"), "P001")
    assert len(trials) == 6 * 2 * 3
    cells = Counter(
        (t.base_level, t.conditions["drift"], t.conditions["input_noise"]) for t in trials
    )
    assert set(cells.values()) == {1} and len(cells) == 36
    assert {t.base_level for t in trials} == set(PAPER_LEVELS)
    for t in trials:
        assert [p.name for p in t.level.probes] == [END_OF_TRIAL]
        assert t.level.probes[0].y == t.level.length and t.after_trial
        assert (len(t.level.drift) == 0) == (
            t.conditions["drift"] == "off" or t.base_level == "b_obstacles_left_center"
        )
        sd = {"none": 0.0, "weak": 0.1, "strong": 0.3}[t.conditions["input_noise"]]
        assert t.level.input_noise_sd == sd
        assert t.level.input_noise_enabled == (sd > 0)
    # The order is random per participant but the same every time it is expanded.
    again = expand(load_study("factorial"), "P001")
    assert [t.label() for t in again] == [t.label() for t in trials]
    assert [t.seed for t in again] == [t.seed for t in trials]
    other = expand(load_study("factorial"), "P002")
    assert [t.label() for t in other] != [t.label() for t in trials]


def test_bundled_paper_study_matches_the_play_command_order_seeds_and_levels():
    trials = expand(load_study("paper"), "P007", session=0, master=5)
    cell, order = plan.level_order(list(PAPER_LEVELS), plan.participant_number("P007"))
    assert [t.base_level for t in trials] == order
    for t in trials:
        lv = load_level(t.base_level)
        # nothing overridden: the very level the paper's situations use, probes included
        assert t.level.content_hash == lv.content_hash and t.level.id == lv.id
        assert t.seed == plan.run_seed(5, "P007", 0, t.index)


def test_seeds_follow_the_plan_for_participant_session_and_position():
    s = load_study("factorial")
    a, b = expand(s, "P010", session=0), expand(s, "P010", session=1)
    assert len({t.seed for t in a}) == len(a)
    assert [t.seed for t in a] != [t.seed for t in b]
    assert [t.seed for t in a] == [plan.run_seed(0, "P010", 0, i) for i in range(len(a))]
    assert [t.seed for t in expand(s, "P010", master=3)] == [
        plan.run_seed(3, "P010", 0, i) for i in range(len(a))
    ]
    # the whole code seeds the trials, as it seeds a play session: codes sharing a
    # number share an order's cell but never a disturbance
    assert expand(s, "anon-x")[0].seed == plan.run_seed(0, "anon-x", 0, 0)
    assert {t.seed for t in expand(s, "Q010")}.isdisjoint({t.seed for t in a})


def test_a_trial_level_round_trips_through_its_toml_and_plays_its_conditions():
    t = next(
        t
        for t in expand(load_study("factorial"), "P003")
        if t.conditions == {"drift": "on", "input_noise": "strong"} and t.base_level.startswith("c")
    )
    again = parse_level(tomllib.loads(t.level_toml()), "stored")
    assert again.content_hash == t.level_hash
    # the engine plays the noise: the same inputs end elsewhere than on the calm level
    calm = next(
        x
        for x in expand(load_study("factorial"), "P003")
        if x.base_level == t.base_level
        and x.conditions["input_noise"] == "none"
        and x.conditions["drift"] == "on"
    )
    ends = []
    for lv in (t.level, calm.level):
        e = Engine(lv, 1)
        e.reset([t.seed])
        for k in range(400):
            e.step([1 if (k // 30) % 2 else -1])
        ends.append(float(e.x[0]))
    assert ends[0] != ends[1]


def test_counterbalanced_block_is_a_balanced_latin_square_over_cells():
    s = study(
        [
            {
                "name": "cb",
                "levels": ["a", "b"],
                "factors": {"drift": ["on", "off"]},
                "order": "counterbalanced",
                "probes": {"level": False},
            }
        ]
    )
    orders = [tuple(t.cell for t in expand(s, f"P{p:03d}")) for p in range(4)]
    assert len(set(orders)) == 4
    # every cell at every position once over the four rows, and every ordered pair once
    for pos in range(4):
        assert sorted(o[pos] for o in orders) == [0, 1, 2, 3]
    pairs = Counter((o[i], o[i + 1]) for o in orders for i in range(3))
    assert set(pairs.values()) == {1} and len(pairs) == 12


def test_fixed_order_repetitions_and_blocks_in_file_order():
    s = study(
        [
            {"name": "practice", "levels": ["practice"], "probes": {"level": False}},
            {
                "name": "main",
                "levels": ["d", "e"],
                "factors": {"input_noise": ["none", "strong"]},
                "repetitions": 2,
            },
        ]
    )
    trials = expand(s, "P1")
    assert [t.block for t in trials] == ["practice"] + ["main"] * 8
    assert [t.cell for t in trials[1:]] == [0, 1, 2, 3, 0, 1, 2, 3]
    assert [t.repetition for t in trials[1:]] == [0] * 4 + [1] * 4
    assert [t.index for t in trials] == list(range(9))
    assert trials[0].level.probes == ()


def test_random_order_differs_between_repetitions_and_participants_but_not_runs():
    s = study([{"name": "r", "levels": list(PAPER_LEVELS), "repetitions": 3, "order": "random"}])
    a = [t.cell for t in expand(s, "P5")]
    assert a == [t.cell for t in expand(s, "P5")]
    reps = [tuple(a[i * 6 : (i + 1) * 6]) for i in range(3)]
    assert len(set(reps)) > 1 and all(sorted(r) == list(range(6)) for r in reps)
    assert a != [t.cell for t in expand(s, "P6")]


def test_probes_at_positions_every_t_seconds_and_after_the_trial():
    s = study(
        [
            {
                "name": "p",
                "levels": ["a"],
                "probes": {"level": True, "at_y": [1000], "every_s": 5, "after_trial": True},
            }
        ]
    )
    (t,) = expand(s, "P1")
    lv = t.level
    ys = [p.y for p in lv.probes]
    assert ys == sorted(ys)
    names = [p.name for p in lv.probes]
    assert "after_cone" in names and "at_1000" in names and names[-1] == END_OF_TRIAL
    periodic = [p.y for p in lv.probes if p.name.startswith("every_5s")]
    assert np.allclose(np.diff([lv.start_y, *periodic]), 5 * lv.descent_speed)
    assert len(periodic) == int((lv.length - lv.start_y) // (5 * lv.descent_speed))
    # the engine fires each one once, the last on the final tick
    e = Engine(lv, 1)
    e.reset([t.seed])
    fired = []
    while not e.done[0]:
        r = e.step([0])
        if r.probe[0] >= 0:
            fired.append((int(r.probe[0]), bool(r.terminated[0])))
    assert [i for i, _ in fired] == list(range(len(lv.probes))) and fired[-1][1]


def test_any_level_field_can_be_overridden_and_custom_factors_apply():
    s = study(
        [
            {
                "name": "o",
                "levels": ["a"],
                "set": {"ship.steer_speed": 100, "drift[0].strength": 90},
                "factors": {"speed": ["slow", "fast"]},
            }
        ],
        factors={
            "speed": {
                "slow": {"ship.descent_speed": 150},
                "fast": {"ship.descent_speed": 240, "level.time_limit": 40},
            }
        },
    )
    slow, fast = expand(s, "P1")
    assert slow.conditions == {"speed": "slow"} and slow.level.descent_speed == 150
    assert fast.level.descent_speed == 240 and fast.level.time_limit == 40
    for t in (slow, fast):
        assert t.level.steer_speed == 100 and t.level.drift[0].strength_min == 90
        assert t.level.id != "a_cone_marked_light" and t.level.id.startswith("a_cone")
    assert slow.level_hash != fast.level_hash


@pytest.mark.parametrize(
    "blocks, extra, message",
    [
        (
            [{"name": "b", "levels": ["a"], "ordr": "random"}],
            {},
            "blocks[0].ordr': unknown key; did you mean 'order'",
        ),
        (
            [{"name": "b", "levels": ["a"], "probes": {"after_trail": True}}],
            {},
            "blocks[0].probes.after_trail': unknown key; did you mean 'after_trial'",
        ),
        ([{"name": "b", "levels": ["a"], "order": "shuffled"}], {}, "blocks[0].order'"),
        ([{"name": "b", "levels": ["a"], "repetitions": 0}], {}, "blocks[0].repetitions'"),
        ([{"name": "b", "levels": ["zz"]}], {}, "blocks[0].levels[0]': level 'zz'"),
        (
            [{"name": "b", "levels": ["a"], "factors": {"drfit": ["on"]}}],
            {},
            "unknown factor; did you mean 'drift'",
        ),
        (
            [{"name": "b", "levels": ["a"], "factors": {"input_noise": ["stong"]}}],
            {},
            "unknown value 'stong'; did you mean 'strong'",
        ),
        (
            [{"name": "b", "levels": ["a"], "set": {"ship.steer_sped": 1}}],
            {},
            "did you mean 'ship.steer_speed'",
        ),
        ([{"name": "b", "levels": ["a"], "set": {"ship.steer_speed": -5}}], {}, "ship.steer_speed"),
        (
            [{"name": "b", "levels": ["a"], "set": {"drift[3].strength": 5}}],
            {},
            "drift[3] does not exist",
        ),
        ([{"name": "b", "levels": ["a"], "probes": {"at_y": [99999]}}], {}, "past the end"),
        (
            [{"name": "b", "levels": ["a"], "probes": {"every_s": 0}}],
            {},
            "blocks[0].probes.every_s'",
        ),
        ([], {}, "field 'blocks'"),
        ([{"name": "b", "levels": ["a"]}, {"name": "b", "levels": ["b"]}], {}, "appears twice"),
        ([{"name": "b", "levels": ["a"]}], {"factors": {"drift": {"x": {}}}}, "built-in factor"),
    ],
)
def test_bad_study_files_fail_with_one_line_naming_file_and_field(blocks, extra, message):
    with pytest.raises(BadInput) as info:
        expand(study(blocks, **extra), "P1")
    text = str(info.value)
    assert text.startswith("t.toml") and "\n" not in text
    assert message in text


def test_study_file_errors_and_the_cli_exit_status(tmp_path):
    bad = tmp_path / "s.toml"
    bad.write_text('[study]\nid = "x"\ntitel = "y"\n[[blocks]]\nname = "b"\nlevels = ["a"]\n')
    with pytest.raises(
        BadInput, match=r"s.toml: field 'study.titel': unknown key; did you mean 'title'"
    ):
        load_study(bad)
    with pytest.raises(BadInput, match="study file not found"):
        load_study(tmp_path / "missing.toml")
    (tmp_path / "syntax.toml").write_text("[study\n")
    with pytest.raises(BadInput, match="TOML syntax error"):
        load_study(tmp_path / "syntax.toml")
    # a level file next to the study is found relative to it
    text = open(load_level("a").source, encoding="utf-8").read()
    text = text.replace('id = "a_cone_marked_light"', 'id = "mine"').replace('aliases = ["a"]', "")
    (tmp_path / "mine.toml").write_text(text)
    ok = tmp_path / "ok.toml"
    ok.write_text('[study]\nid = "x"\n[[blocks]]\nname = "b"\nlevels = ["mine.toml"]\n')
    assert expand(load_study(ok), "P1")[0].base_level == "mine"


def test_screenshot_caption_shows_the_input_noise_condition(tmp_path):
    import pygame
    from soclab.experiment.bot import LookAheadBot
    from soclab.levels.screenshot import noise_indicator, screenshot

    by = {
        t.conditions["input_noise"]: t
        for t in expand(load_study("factorial"), "P1")
        if t.base_level == PAPER_LEVELS[0] and t.conditions["drift"] == "on"
    }
    assert noise_indicator(by["none"].level) == ""
    assert noise_indicator(by["weak"].level) == "  input noise: weak"
    assert noise_indicator(by["strong"].level) == "  input noise: strong"
    shots = [
        pygame.image.load(
            str(screenshot(by[n].level, tmp_path / f"{n}.png", LookAheadBot(1).act, at_y=0, seed=1))
        )
        for n in ("none", "weak")
    ]
    a, b = (pygame.surfarray.array3d(s) for s in shots)
    assert a.shape == b.shape and not np.array_equal(
        a, b
    )  # ship at the start in both: only the caption differs
