"""Planning a participant session: codes, counterbalanced level order, run seeds.

The order of the study levels is a row of a **balanced Latin square** chosen by the
participant's number, so every level appears equally often at every position and
follows every other level equally often (Williams design). The row (the
*counterbalancing cell*) and every run seed are stored with the session, so a
resumed session keeps both.

Run seeds come from ``SeedSequence([master, session, order, *code])`` (docs/design.md
§3), where ``code`` is the *whole* participant code, one number per character: the
same code, session and level position always meet the same disturbance, no two
positions share one, and no two codes share one. Codes are case-sensitive and used
exactly as typed (``P001`` and ``p001`` are two participants).

Only the level *order* comes from the code's number, so that the Latin square stays
balanced over consecutive numbers whatever letters a lab uses: ``P001``, ``Q001``,
``p001`` and ``P1`` are in the same counterbalancing cell (same order) but meet
different disturbances. (Before this, the seed came from the number too, so such
codes shared their disturbances as well; the seeds of every session are stored with
it, so sessions recorded then keep theirs when resumed or replayed.)
"""

from __future__ import annotations

from soclab.common.seeding import (
    CODE_PATTERN,
    balanced_latin_square,
    code_entropy,
    participant_number,
    run_seed,
    validate_code,
)

__all__ = [
    "CODE_PATTERN",
    "balanced_latin_square",
    "code_entropy",
    "level_order",
    "participant_number",
    "run_seed",
    "validate_code",
]


def level_order(levels: list[str], participant: int) -> tuple[int, list[str]]:
    """The counterbalancing cell and the level order for a participant number."""
    rows = balanced_latin_square(len(levels))
    cell = participant % len(rows)
    return cell, [levels[i] for i in rows[cell]]
