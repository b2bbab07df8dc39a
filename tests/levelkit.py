"""Tiny builders of level tables for tests, so each test states only what it varies."""

from __future__ import annotations

import copy
from typing import Any

from soclab.levels.format import parse_level
from soclab.levels.level import Level

BASE: dict[str, Any] = {
    "level": {"id": "t", "length": 2000},
    "walls": {"left": [[250, 0], [250, 2000]], "right": [[550, 0], [550, 2000]]},
}


def level_table(**sections: Any) -> dict[str, Any]:
    """A minimal valid level table with sections replaced or added."""
    table = copy.deepcopy(BASE)
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(table.get(key), dict):
            table[key].update(value)
        else:
            table[key] = value
    return table


def make_level(**sections: Any) -> Level:
    return parse_level(level_table(**sections), "<test>")


#: A short level with a marked drift, one obstacle at x = ``{ox}`` and one probe, as
#: TOML text (``STUDY_LEVEL.format(id=..., ox=...)``): a trial a study plays in seconds.
STUDY_LEVEL = """
[level]
id = "{id}"
length = 560
[walls]
left = [[250, 0], [250, 560]]
right = [[550, 0], [550, 560]]
[[obstacles]]
x = {ox}
y = 380
r = 25
[[drift]]
y0 = 150
y1 = 500
direction = "right"
strength = 60
marker = "yellow"
[[probes]]
y = 300
name = "mid"
"""
