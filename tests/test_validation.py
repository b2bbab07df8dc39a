"""Declarative validation beyond level files: memory, fit settings, play options, parameters.

Each input is a pydantic model with unknown keys forbidden; every problem is one
BadInput line naming the source, the field and the value (docs/design.md §8).
"""

from __future__ import annotations

import numpy as np
import pytest
from soclab.analysis.fit.optimise import FitSettings
from soclab.common.errors import BadInput
from soclab.experiment.session_options import check_play_options
from soclab.experiment.session_setup import PlayOptions
from soclab.model.memory import DEFAULT_MEMORY, load_memory
from soclab.model.params import ModelParams
from soclab.model.params_input import params_from_input


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ('[[chunk]]\nstrategy = "stay"\nreliabilty = 0.5\n', "did you mean 'reliability'?"),
        ("reliability_treshold = 0.4\n", "did you mean 'reliability_threshold'?"),
        ('[[chunk]]\nstrategy = "sty"\nreliability = 0.5\n', "unknown strategy 'sty'"),
        ('[[chunk]]\nposition = "middle"\nstrategy = "a"\nreliability = 1\n', "'middle'"),
        ('[[chunk]]\nstrategy = "stay"\nreliability = nan\n', "chunk[0].reliability"),
        ('[[chunk]]\nstrategy = "stay"\nreliability = 1.5\n', "must be <= 1, got 1.5"),
    ],
)
def test_bad_memory_file_is_one_line_naming_the_field(tmp_path, body, expected):
    path = tmp_path / "memory.toml"
    path.write_text(body)
    with pytest.raises(BadInput) as exc:
        load_memory(path)
    msg = one_line(exc)
    assert msg.startswith(f"{path}: ") and expected in msg


def test_memory_resolves_most_specific_chunk(tmp_path):
    path = tmp_path / "memory.toml"
    path.write_text(
        'reliability_threshold = 0.3\n[[chunk]]\nstrategy = "a"\nreliability = 0.4\n'
        '[[chunk]]\nformation = "cone"\nstrategy = "a"\nreliability = 0.9\n'
    )
    mem = load_memory(path)
    from soclab.model.memory import STRATEGY_CODES
    from soclab.model.perception import FORMATION_NAMES

    a = STRATEGY_CODES["a"]
    cone = FORMATION_NAMES.index("cone")
    assert mem.threshold == 0.3
    assert np.all(mem.reliability[cone, :, :, a] == 0.9)
    others = np.delete(mem.reliability[..., a], cone, axis=0)
    assert np.all(others == 0.4)
    assert load_memory(DEFAULT_MEMORY).reliability.max() <= 1.0


@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        ({"sim_reps": 0}, "field 'sim_reps': must be >= 1, got 0"),
        (
            {"stats": "drift"},
            "field 'stats': must be 'counts', 'counts+drift' or 'counts+ratings', got 'drift'",
        ),
        ({"smooth": 1}, "field 'smooth': expected true or false"),
        ({"popsize": 2.5}, "field 'popsize': expected a whole number"),
    ],
)
def test_bad_fit_settings(kw, expected):
    with pytest.raises(BadInput) as exc:
        FitSettings(**kw).validated()
    assert expected in one_line(exc)


@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        ({"agent": "robot"}, "'--agent': must be 'keyboard', 'bot' or 'model', got 'robot'"),
        ({"probe_every": -1.0}, "'--probe-every': must be > 0, got -1"),
        ({"break_seconds": float("nan")}, "'--break-seconds': must be finite, got nan"),
        ({"model_k": 1.5}, "'--k': must be <= 1, got 1.5"),
    ],
)
def test_bad_play_options(kw, expected):
    with pytest.raises(BadInput) as exc:
        check_play_options(PlayOptions(participant="P001", **kw))
    assert expected in one_line(exc)


def test_model_params_from_input_round_trip_and_errors():
    full = ModelParams.full(k=0.3, threshold=0.7)
    assert params_from_input(full.to_dict()) == full
    assert params_from_input({"variant": "baseline", "k": None, "threshold": None}) == (
        ModelParams.baseline()
    )
    cases = [
        (
            {"aproach_s": 0.3},
            "field 'aproach_s': unknown field 'aproach_s' (did you mean 'approach_s'?)",
        ),
        ({"k": float("nan")}, "field 'k': must be finite, got nan"),
        ({"k": "0.5"}, "field 'k': expected a number, got '0.5'"),
        ({"k": 1.5}, "'k': must lie in [0, 1], got 1.5"),
        ({"window_ticks": 2.5}, "field 'window_ticks': expected a whole number, got 2.5"),
    ]
    for extra, expected in cases:
        with pytest.raises(BadInput) as exc:
            params_from_input(full.to_dict() | extra, "run 7")
        msg = one_line(exc)
        assert msg.startswith("run 7: ") and expected in msg, msg
