"""A study's trials of one base level are simulated in one batch, and every run is the
run it is when its trial is simulated alone: the bank's statistics, and so the fit, do
not depend on the grouping."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.analysis.fit.bank import SimBank
from soclab.analysis.fit.level_group import plan_tasks
from soclab.analysis.fit.run_stats import task_level
from soclab.levels.engine import Engine
from soclab.levels.study import expand, load_study
from soclab.levels.variants import variant_key


def _trials(base: str) -> dict[str, str]:
    """TOML text of the factorial study's trial levels of ``base``, by id."""
    return {
        t.level.id: t.level_toml()
        for t in expand(load_study("factorial"), "B01")
        if t.base_level == base
    }


def test_a_base_levels_trials_in_one_batch_give_the_bank_they_give_alone():
    texts = _trials("a_cone_marked_light")
    ids = sorted(texts)
    assert len(ids) == 6
    # unequal runs per trial, as allocate_reps gives them
    reps = {lv: 1 + i % 3 for i, lv in enumerate(ids)}
    bases = dict.fromkeys(ids, "a_cone_marked_light")
    args = dict(level_texts=texts, level_reps=reps, bases=bases)
    grouped = SimBank(ids, 3, 7, **args)
    alone = SimBank(ids, 3, 7, **args)
    assert len(set(grouped._group_of.values())) == 1
    alone._group_of = {lv: lv for lv in ids}
    points = [None, (12, 32), (28, 8)]
    for bank in (grouped, alone):
        bank.ensure(points)
    for get in ("stats", "drift", "parts"):
        a, b = getattr(grouped, get)(points), getattr(alone, get)(points)
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), get
    assert grouped.n_simulated_runs == alone.n_simulated_runs == 3 * sum(reps.values())


def test_levels_the_model_sees_differently_are_not_grouped():
    a = task_level("a", None)
    b = task_level("b", None)
    assert variant_key(a) != variant_key(b)
    with pytest.raises(ValueError, match="differ only in drift and noise"):
        Engine.of_variants([a, b], [1, 1])
    trials = [task_level(lv, text) for lv, text in _trials("d_unmarked_medium_long").items()]
    assert len({variant_key(lv) for lv in trials}) == 1


def test_tasks_share_a_groups_points_and_stay_within_their_runs():
    missing = {"x": list(range(10)), "y": list(range(10)), "z": list(range(7))}
    group_of = {"x": "g", "y": "g", "z": "z"}
    reps = {"x": 2, "y": 3, "z": 10}
    tasks = plan_tasks(missing, group_of, reps, 40)
    # group g: 50 runs -> 2 tasks of 5 points of x and y each; z: 70 runs -> 2 of 4 and 3
    assert tasks == [
        [("x", [0, 1, 2, 3, 4]), ("y", [0, 1, 2, 3, 4])],
        [("x", [5, 6, 7, 8, 9]), ("y", [5, 6, 7, 8, 9])],
        [("z", [0, 1, 2, 3])],
        [("z", [4, 5, 6])],
    ]
    assert plan_tasks({"x": [], "z": [1]}, group_of, reps, 40) == [[("z", [1])]]
