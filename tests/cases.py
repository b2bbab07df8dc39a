"""Parameter grids over the six paper levels, with most cases kept for the full suite.

The equality tests of the compiled kernels run on every paper level in two settings;
the quick subset (``-m "not slow"``) keeps a few of those cases, chosen to cover a
stochastic drift, an unmarked drift, obstacles and both settings, and the full suite
runs them all.
"""

from __future__ import annotations

from collections.abc import Collection

import pytest
from soclab.levels.registry import PAPER_LEVELS


def paper_level_cases(
    quick: Collection[tuple[str, bool]], ids: tuple[str, str]
) -> list[pytest.param]:
    """(level id, setting) for every paper level and both settings (False, True), as
    pytest params named ``level-ids[setting]``. ``quick`` holds the cases of the quick
    subset as (the level's letter, setting); the others are marked slow."""
    return [
        pytest.param(
            level_id,
            setting,
            id=f"{level_id}-{ids[setting]}",
            marks=() if (level_id[0], setting) in quick else pytest.mark.slow,
        )
        for level_id in PAPER_LEVELS
        for setting in (False, True)
    ]
