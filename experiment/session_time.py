"""How long a session takes: its breaks, and an estimate said before it starts.

The break before each run (:func:`breaks`) is the least time the break screen stays
before SPACE continues: ``--break-seconds`` when given, else a study's own
``[study] breaks`` (between two trials of a block, and before each block), else
:data:`DEFAULT_BREAK_S`. Unpaced sessions (``--fast``) have none: nobody rests.

The estimate (:func:`estimate`) adds what the plan fixes: each run's play time at
the level's descent speed (crashes do not slow the descent, so this is exact unless
a time limit ends a run), the ratings it asks for, and the breaks' minima. What a
person adds cannot be planned and is an assumption, named in the line printed: about
:data:`RATING_S` per rating (answer and the 1 s countdown), breaks no longer than
their minimum, and the consent, instructions and end screens (not counted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from soclab.experiment.study_plan import SessionPlan
from soclab.levels.registry import PRACTICE_LEVEL
from soclab.levels.study import END_OF_TRIAL

#: Minimum break between runs when neither --break-seconds nor the study says.
DEFAULT_BREAK_S = 10.0
#: Seconds a person takes per rating: reading and answering (~4 s), then the 1 s
#: countdown before play resumes. An assumption, said with every estimate.
RATING_S = 5.0
#: A simulated participant answers at once; only the countdown remains.
RATING_S_SIMULATED = 1.0


def _block(plan: SessionPlan, i: int) -> str | None:
    """The study block of run ``i`` (None: the practice or a session of plain levels)."""
    study = plan.meta[i].get("study", {}) if i < len(plan.meta) else {}
    return study.get("block")


def breaks(
    plan: SessionPlan,
    break_seconds: float | None,
    study_breaks=None,
    *,
    paced: bool = True,
) -> list[float]:
    """The least break before each run of ``plan`` (0 before the first).

    ``break_seconds``: ``--break-seconds`` (None: not given); ``study_breaks``: the
    study file's ``[study] breaks`` (levels.study_schema.Breaks) or None.
    """
    out = [0.0] * len(plan.order)
    if not paced:
        return out
    default = DEFAULT_BREAK_S if break_seconds is None else float(break_seconds)
    within = between = default
    if study_breaks is not None and break_seconds is None:
        if study_breaks.between_trials is not None:
            within = float(study_breaks.between_trials)
        if study_breaks.between_blocks is not None:
            between = float(study_breaks.between_blocks)
    for i in range(1, len(plan.order)):
        block, before = _block(plan, i), _block(plan, i - 1)
        new_block = block is not None and block != before
        out[i] = between if new_block else within
    return out


def ratings_of(plan: SessionPlan, i: int, probe_every: float | None) -> int:
    """How many ratings run ``i`` asks for: its level's probes, the end question, periodic ones."""
    level = plan.levels[plan.order[i]]
    end = plan.end_probe[i] if i < len(plan.end_probe) else None
    inside = [p for p in level.probes if p.y <= level.length]
    n = sum(1 for p in inside if not p.name == end == END_OF_TRIAL)  # asked once, at the end
    n += 1 if end is not None else 0
    if probe_every:
        n += math.floor(level.duration / probe_every)
    return n


@dataclass(frozen=True)
class Estimate:
    """What the runs from ``start`` on take: play, ratings and breaks, in seconds."""

    runs: int
    practice: bool
    play_s: float
    ratings: int
    rating_s: float
    breaks: int
    break_s: float
    paced: bool

    @property
    def total_s(self) -> float:
        return self.play_s + self.ratings * self.rating_s + self.break_s

    def minutes(self) -> int:
        """The whole estimate in minutes, rounded up (what a participant is told)."""
        return max(1, math.ceil(self.total_s / 60))

    def line(self) -> str:
        """The experimenter's line: the total, then what it is made of."""
        runs = f"{self.runs} runs" + (" (practice included)" if self.practice else "")
        if not self.paced:
            return (
                f"{runs}: {self.play_s / 60:.1f} min of play at 60 Hz; unpaced (--fast): "
                "no breaks, played as fast as the machine allows"
            )
        return (
            f"{runs}: about {self.minutes()} min: {self.play_s / 60:.1f} min of play, "
            f"{self.ratings} ratings (~{self.rating_s:g} s each), {self.breaks} breaks "
            f"(at least {self.break_s / 60:.1f} min together); consent and instructions "
            "not counted"
        )


def estimate(
    plan: SessionPlan,
    break_before: list[float],
    probe_every: float | None = None,
    *,
    start: int = 0,
    person: bool = True,
    paced: bool = True,
) -> Estimate:
    """The estimate of the runs ``start..`` of ``plan`` (see the module docstring)."""
    idx = range(start, len(plan.order))
    played = [b for i, b in zip(idx, break_before[start:], strict=True) if i > start and b >= 0]
    return Estimate(
        runs=len(idx),
        practice=any(plan.order[i] == PRACTICE_LEVEL for i in idx),
        play_s=sum(plan.levels[plan.order[i]].duration for i in idx),
        ratings=sum(ratings_of(plan, i, probe_every) for i in idx),
        rating_s=RATING_S if person else RATING_S_SIMULATED,
        breaks=len(played),
        break_s=float(sum(played)),
        paced=paced,
    )
