"""What the options of ``soclab play`` may be, declared once (docs/design.md §8).

:func:`check_play_options` validates a :class:`~soclab.experiment.session_setup.PlayOptions`
with the pydantic model below before a session starts, so a wrong value (from the
command line or from a script building the options) is one line naming the option and
the value, exit status 2, and nothing is recorded.
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass
from typing import Annotated, Any, Literal

from pydantic import Field
from soclab.common.validation import Flag, InputModel, Number, Text, Whole, validate

Unit = Annotated[Number, Field(ge=0, le=1)]


class PlayOptionsInput(InputModel):
    """The options of one session (field names as in PlayOptions)."""

    participant: Text
    db: Text | None = None
    pilot: Flag = False
    levels: list[Text] | None = None
    agent: Literal["keyboard", "bot", "model"] = "keyboard"
    practice: Flag = True
    scale: Literal["1-7", "0-100"] | None = None
    probe_every: Annotated[Number, Field(gt=0)] | None = None
    break_seconds: Annotated[Number, Field(ge=0)] | None = None
    master_seed: Annotated[Whole, Field(ge=0)] | None = None
    model_k: Unit | None = None
    model_threshold: Unit | None = None
    model_baseline: Flag = False
    protocol: Text | None = None
    screenshot_dir: Text | None = None
    auto_screenshots: Flag = False
    window_scale: Annotated[Number, Field(gt=0, le=10)] = 1.5
    study: Text | None = None
    paced: Flag = True


#: The command-line spelling of each option, for messages.
OPTION_NAMES = {name: "--" + name.replace("_", "-") for name in PlayOptionsInput.model_fields} | {
    "master_seed": "--seed",
    "model_k": "--k",
    "model_threshold": "--threshold",
    "model_baseline": "--baseline",
    "practice": "--no-practice",
    "window_scale": "window_scale",
    "paced": "--fast",
}


def check_play_options(options: Any) -> PlayOptionsInput:
    """Validate session options; a problem is a one-line BadInput naming the option."""
    if isinstance(options, dict):
        data = dict(options)
    else:  # field by field: the database is an open object, checked when it was opened
        assert is_dataclass(options)
        data = {f.name: getattr(options, f.name) for f in fields(options)}
    if data.get("db") is not None and not isinstance(data["db"], str):
        data["db"] = str(data["db"].display_url)
    return validate(PlayOptionsInput, data, "soclab play", names=OPTION_NAMES)
