"""A study's level-field overrides: which dotted paths a study may set, and setting them.

A block's ``set`` and a custom factor's values override fields of a level table by
dotted path (``"ship.steer_speed" = 100``, ``"drift[0].strength" = 90``, a whole
``drift`` array or one entry). :func:`check_paths` refuses a path that names no
overridable field (with the nearest one that does), and :func:`apply` sets one in a
level table, refusing a path that indexes into what is not an array or a table
(after an earlier override replaced it). The level built from the table is then
validated like any level file, so the overriding values are type-checked there.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

from soclab.common.errors import BadInput
from soclab.levels.study_schema import suggest

#: Level fields a study may override (dotted paths), by section; ``drift[i]`` etc.
#: address one zone. Whole sections/arrays (``drift``, ``input_noise``) may be replaced.
LEVEL_KEYS: dict[str, tuple[str, ...]] = {
    "level": ("version", "title", "description", "length", "time_limit", "width"),
    "ship": (
        "descent_speed",
        "steer_speed",
        "fov",
        "view_above",
        "start_x",
        "start_y",
        "hull_width",
        "hull_height",
        "suspend_after_crash",
    ),
    "walls": ("left", "right"),
    "input_noise": ("enabled", "segments", "level", "sd", "tau"),
    "drift[]": (
        "y0",
        "y1",
        "height",
        "kind",
        "direction",
        "strength",
        "marker",
        "segment_min",
        "segment_max",
    ),
    "obstacles[]": ("x", "y", "r"),
    "probes[]": ("y", "name"),
}
_PART = re.compile(r"^([a-z_]+)(?:\[(\d+)\])?$")


def check_paths(source: str, where: str, sets: Mapping[str, Any]) -> None:
    for path in sets:
        _split(source, f'{where}."{path}"', path)


_ARRAYS = ("drift", "obstacles", "probes")


def _split(source: str, where: str, path: str) -> list[tuple[str, int | None]]:
    """A dotted override path as (key, index) parts, checked against LEVEL_KEYS.

    Allowed: ``section.key`` (``ship.steer_speed``), ``array[i].key``
    (``drift[0].strength``), a whole array or one entry (``drift``, ``drift[1]``) and
    the whole ``input_noise`` table.
    """
    parts: list[tuple[str, int | None]] = []
    for text in path.split("."):
        m = _PART.match(text)
        parts.append(("", None) if m is None else (m.group(1), _int(m.group(2))))
    head, index = parts[0]
    if len(parts) == 1:
        ok = head in _ARRAYS or (head == "input_noise" and index is None)
    elif len(parts) == 2 and parts[1][1] is None:
        is_array = head in _ARRAYS
        section = f"{head}[]" if is_array else head
        ok = section in LEVEL_KEYS and (index is not None) == is_array
        ok = ok and parts[1][0] in LEVEL_KEYS[section]
    else:
        ok = False
    if not ok:
        every = [f"{s}.{k}" for s, ks in LEVEL_KEYS.items() for k in ks] + list(_ARRAYS)
        bare = re.sub(r"\[\d+\]", "[]", path)
        raise BadInput(
            f"{source}: field '{where}': {path!r} is not an overridable level field"
            f"{suggest(bare, every)}"
        )
    return parts


def _int(text: str | None) -> int | None:
    return None if text is None else int(text)


def apply(table: dict[str, Any], source: str, where: str, path: str, value: Any) -> None:
    """Set one dotted path in a level table (in place)."""
    parts = _split(source, where, path)
    head, index = parts[0]
    if len(parts) == 1 and index is None:
        table[head] = copy.deepcopy(value)
        return

    def not_a(kind: str, what: str, got: Any) -> BadInput:
        return BadInput(
            f"{source}: field '{where}': cannot set {path!r}: {what} is not {kind} "
            f"(an earlier override made it {got!r:.60})"
        )

    if index is None:
        node = table.setdefault(head, {})
        if not isinstance(node, dict):
            raise not_a("a table", f"'{head}'", node)
    else:
        items = table.get(head, [])
        if not isinstance(items, list):
            raise not_a("an array", f"'{head}'", items)
        if index >= len(items):
            raise BadInput(
                f"{source}: field '{where}': {head}[{index}] does not exist; "
                f"the level has {len(items)} {head} entries"
            )
        if len(parts) == 1:
            items[index] = copy.deepcopy(value)
            return
        node = items[index]
        if not isinstance(node, dict):
            raise not_a("a table", f"'{head}[{index}]'", node)
    node[parts[1][0]] = copy.deepcopy(value)
