"""A fit on a study names its trial levels by base level and conditions, and every
participant of the study meets the same trial levels, so they share one bank."""

from __future__ import annotations

from soclab.analysis.fit.io import trial_labels
from soclab.experiment.study_plan import study_config
from soclab.levels.study import expand, load_study


def _config(study, code: str) -> dict:
    return study_config(study, code, 0, 0, expand(study, code, session=0, master=0), None)


def test_factorial_trials_are_named_by_level_and_conditions_and_shared_by_participants():
    study = load_study("factorial")
    one, two = _config(study, "P001"), _config(study, "P002")
    labels = trial_labels({1: one})
    # 36 cells; drift off changes nothing on level b, whose two cells share a level
    assert len(labels) == 33 and len(set(labels.values())) == 33
    by_name = {v: k for k, v in labels.items()}
    lid = by_name["a_cone_marked_light · drift=on · input_noise=weak"]
    assert lid.startswith("a_cone_marked_light-")
    assert "b_obstacles_left_center · drift=on|off · input_noise=none" in by_name
    # another participant plays the trials in another order but on the very same levels
    assert [t["level_id"] for t in one["study"]["trials"]] != [
        t["level_id"] for t in two["study"]["trials"]
    ]
    assert trial_labels({2: two}) == labels
    assert trial_labels({1: one, 2: two}) == labels
    assert set(one["level_files"]) == set(two["level_files"])


def test_sessions_without_a_study_give_no_names():
    assert trial_labels({1: {}, 2: {"level_files": {}}}) == {}
