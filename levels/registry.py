"""Where levels come from: the bundled paper levels, or any level file by path.

``load_level`` accepts a bundled id (``a_cone_marked_light``), its alias (``a``)
or a path to a TOML file, so every command takes levels the same way.

A level file may not take a bundled level's id unless it *is* that level (same
content hash): runs are grouped by level id in every analysis, so a changed copy
under a bundled id would be pooled with the real one.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from soclab.common.errors import BadInput
from soclab.levels.format import load_level_file
from soclab.levels.level import Level

BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"

#: The six situations of the paper's evaluation (docs/design.md §2), in the paper's order.
PAPER_LEVELS: tuple[str, ...] = (
    "a_cone_marked_light",
    "b_obstacles_left_center",
    "c_cone_stochastic",
    "d_unmarked_medium_long",
    "e_unmarked_medium_short",
    "f_unmarked_light_long",
)
PRACTICE_LEVEL = "practice"


@cache
def bundled_levels() -> dict[str, Level]:
    """All bundled levels by id, paper levels first."""
    found = {p.stem: load_level_file(p) for p in sorted(BUNDLED_DIR.glob("*.toml"))}
    for stem, level in found.items():
        if level.id != stem:
            raise RuntimeError(
                f"{BUNDLED_DIR / stem}.toml: level.id {level.id!r} differs from its file name"
            )
    ordered = {i: found[i] for i in PAPER_LEVELS}
    ordered.update({i: lv for i, lv in found.items() if i not in ordered})
    return ordered


def resolve_id(name: str) -> str | None:
    """The bundled id for an id or alias, or None."""
    levels = bundled_levels()
    if name in levels:
        return name
    for level_id, level in levels.items():
        if name in level.aliases:
            return level_id
    return None


def load_level(name: str | Path) -> Level:
    """A bundled level by id or alias, or a level file by path."""
    text = str(name)
    level_id = resolve_id(text)
    if level_id is not None:
        return bundled_levels()[level_id]
    if text.endswith(".toml") or Path(text).exists():
        return check_not_bundled_id(load_level_file(text))
    known = ", ".join(
        f"{lv.id} ({'/'.join(lv.aliases)})" if lv.aliases else lv.id
        for lv in bundled_levels().values()
    )
    raise BadInput(f"level {text!r}: unknown level id or file; bundled levels: {known}")


def check_not_bundled_id(level: Level) -> Level:
    """``level`` (read from a file), unless it takes a bundled level's id with other content.

    Raises :class:`BadInput` naming the file, the id and both content hashes.
    """
    bundled = bundled_levels().get(level.id)
    if bundled is None or bundled.content_hash == level.content_hash:
        return level
    raise BadInput(
        f"{level.source}: field 'level.id': {level.id!r} is the id of a bundled level "
        f"with other content (hash {level.content_hash[:12]}, bundled {bundled.content_hash[:12]}); "
        "give the file its own id"
    )


def paper_levels() -> list[Level]:
    """The six paper levels in order a-f."""
    return [bundled_levels()[i] for i in PAPER_LEVELS]
