"""Import level files of the original COMPAS Moonlander project into our format.

The original files (JSON) hold wall polylines as numbered ``segments``, circle
``obstacles``, drift zones in ``distortion`` with rgb colour strings, probe
positions in ``questionnaires`` and an ``input_noise`` list. Speeds and drift
strengths are in px per frame at 60 fps in most files (``--units per-frame``);
one file was read by the original headless simulator as px/s
(``--units per-second``). The original wrote stochastic drift out as many short
uniform zones coloured rgb(252,0,99); those stay uniform zones here, with the
purple (stochastic) marker, so the disturbance is exactly the original one.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import tomli_w
from soclab.common.errors import BadInput
from soclab.levels.format import parse_level
from soclab.levels.level import Level

#: The original's marker colours and what they mean (docs/design.md §1, compas-levels/README).
COMPAS_COLOURS: dict[str, str] = {
    "rgb(248,252,3)": "yellow",
    "rgb(252,177,3)": "orange",
    "rgb(252,82,3)": "red",
    "rgb(252,0,99)": "purple",
}
FPS = 60.0
UNITS = ("per-frame", "per-second")


def _field(src: str, data: dict, key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in data:
        raise BadInput(f"{src}: field '{key}': missing")
    value = data[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise BadInput(f"{src}: field '{key}': unexpected value {value!r:.60}")
    return value


def _num(src: str, where: str, obj: Any, key: str, default: float | None = None) -> float:
    """``obj[key]`` as a finite float, or a one-line BadInput naming file, field and value."""
    name = f"{where}.{key}" if where else key
    if not isinstance(obj, dict):
        raise BadInput(f"{src}: field '{where}': expected an object, got {obj!r:.60}")
    if key not in obj:
        if default is not None:
            return default
        raise BadInput(f"{src}: field '{name}': missing")
    value = obj[key]
    try:
        number = float(value) if isinstance(value, int | float) else math.nan
    except OverflowError:  # an integer too large for a float
        number = math.inf
    if isinstance(value, bool) or not math.isfinite(number):
        raise BadInput(f"{src}: field '{name}': expected a finite number, got {value!r:.60}")
    return number


def _items(src: str, data: dict, key: str) -> list:
    """An optional list field (obstacles, questionnaires, input_noise)."""
    value = data.get(key, [])
    if not isinstance(value, list):
        raise BadInput(f"{src}: field '{key}': expected a list, got {value!r:.60}")
    return value


def _walls(src: str, segments: dict, width: float) -> tuple[list[list[float]], list[list[float]]]:
    """Split the numbered polylines into one left and one right wall, top to bottom."""
    left: list[list[list[float]]] = []
    right: list[list[list[float]]] = []
    for key, points in segments.items():
        if not isinstance(points, list):
            raise BadInput(f"{src}: field 'segments.{key}': expected a list of {{x, y}} points")
        pts = [
            [_num(src, f"segments.{key}[{i}]", p, "x"), _num(src, f"segments.{key}[{i}]", p, "y")]
            for i, p in enumerate(points)
        ]
        if len(pts) < 2:
            raise BadInput(f"{src}: field 'segments.{key}': a wall segment needs two points")
        (left if pts[0][0] < width / 2 else right).append(pts)

    def join(polys: list[list[list[float]]]) -> list[list[float]]:
        out: list[list[float]] = []
        for poly in sorted(polys, key=lambda p: (p[0][1], p[-1][1])):
            for pt in poly:
                if not out or out[-1] != pt:
                    out.append(pt)
        return out

    return join(left), join(right)


def compas_to_dict(
    data: dict, source: str, level_id: str, units: str = "per-frame", with_input_noise: bool = False
) -> dict:
    """Convert parsed COMPAS JSON to our level table structure (see levels/format.py)."""
    if units not in UNITS:
        raise BadInput(f"--units: expected one of {', '.join(UNITS)}, got {units!r}")
    scale = FPS if units == "per-frame" else 1.0
    width = 800.0
    segments = _field(source, data, "segments", dict)
    left, right = _walls(source, segments, width)
    if not left or not right:
        raise BadInput(f"{source}: field 'segments': could not find both a left and a right wall")
    length = min(left[-1][1], right[-1][1])
    speed = _num(source, "", data, "speed") * scale
    steer = _num(source, "", data, "input_strength") * scale

    drift = []
    for i, z in enumerate(_field(source, data, "distortion", list)):
        where = f"{source}: field 'distortion[{i}]"
        if not isinstance(z, dict):
            raise BadInput(f"{where}': expected an object, got {z!r:.60}")
        if z.get("type", "uniform") != "uniform":
            raise BadInput(f"{where}.type': unsupported drift type {z.get('type')!r}")
        colour = z.get("color")
        if colour is not None and re.sub(r"\s", "", str(colour)) not in COMPAS_COLOURS:
            raise BadInput(f"{where}.color': unknown marker colour {colour!r}")
        direction = {"toLeft": "left", "toRight": "right"}.get(z.get("dir"))
        if direction is None:
            raise BadInput(f"{where}.dir': expected 'toLeft' or 'toRight', got {z.get('dir')!r}")
        drift.append(
            {
                "y0": _num(source, f"distortion[{i}]", z, "start_y"),
                "height": _num(source, f"distortion[{i}]", z, "height"),
                "kind": "uniform",
                "direction": direction,
                "strength": _num(source, f"distortion[{i}]", z, "strength") * scale,
                "marker": "none"
                if colour is None
                else COMPAS_COLOURS[re.sub(r"\s", "", str(colour))],
            }
        )
    obstacles = [
        {
            "x": _num(source, f"obstacles[{i}]", o, "x"),
            "y": _num(source, f"obstacles[{i}]", o, "y"),
            "r": _num(source, f"obstacles[{i}]", o, "radius"),
        }
        for i, o in enumerate(_items(source, data, "obstacles"))
    ]
    probes = [
        {
            "y": _num(source, f"questionnaires[{i}]", q, "y"),
            "name": str(q.get("questionnaireName", "probe")).removesuffix(".json"),
        }
        for i, q in enumerate(_items(source, data, "questionnaires"))
    ]
    noise = [
        [
            _num(source, f"input_noise[{i}]", n, "y"),
            _num(source, f"input_noise[{i}]", n, "modifier"),
        ]
        for i, n in enumerate(_items(source, data, "input_noise"))
    ]
    return {
        "level": {
            "id": level_id,
            "version": 1,
            "title": f"COMPAS {Path(source).stem}",
            "description": f"Imported from {Path(source).name} with units {units}.",
            "length": length,
            "width": width,
        },
        "ship": {
            "start_x": _num(source, "", data, "start_x", 400.0),
            "start_y": _num(source, "", data, "start_y", 250.0),
            "descent_speed": speed,
            "steer_speed": steer,
            "fov": _num(source, "", data, "fov_height", 320.0),
        },
        "walls": {"left": left, "right": right},
        "obstacles": obstacles,
        "drift": drift,
        "input_noise": {"enabled": with_input_noise, "segments": noise},
        "probes": probes,
    }


def _no_constant(src: Path):
    """json's ``parse_constant``: NaN and Infinity are not numbers a level can hold."""

    def refuse(name: str) -> float:
        raise BadInput(f"{src}: JSON value {name} is not a finite number")

    return refuse


def import_compas(
    path: str | Path, out: str | Path, units: str = "per-frame", with_input_noise: bool = False
) -> Level:
    """Convert one COMPAS JSON file to a validated TOML level file at ``out``.

    The output is written only after it validates, and atomically, so a failed
    import never leaves a half-written level behind.
    """
    src = Path(path)
    try:
        data = json.loads(src.read_text(encoding="utf-8"), parse_constant=_no_constant(src))
    except FileNotFoundError:
        raise BadInput(f"{src}: file not found") from None
    except UnicodeDecodeError as exc:
        raise BadInput(
            f"{src}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
            "expected a COMPAS level in JSON"
        ) from None
    except OSError as exc:
        raise BadInput(f"{src}: cannot read: {exc.strerror or exc}") from None
    except RecursionError:
        raise BadInput(f"{src}: JSON nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise BadInput(f"{src}: JSON syntax error at line {exc.lineno}: {exc.msg}") from None
    except BadInput:
        raise
    except ValueError as exc:  # e.g. an integer literal with thousands of digits
        raise BadInput(f"{src}: unreadable JSON: {exc}") from None
    if not isinstance(data, dict):
        raise BadInput(f"{src}: expected a JSON object at the top level")
    level_id = "compas_" + re.sub(r"[^a-z0-9_\-]", "_", src.stem.lower())
    table = compas_to_dict(data, str(src), level_id, units, with_input_noise)
    level = parse_level(table, str(src))
    dest = Path(out)
    if dest.is_dir():
        dest = dest / f"{level_id}.toml"
    header = (
        f"# Imported from {src.name} (COMPAS Moonlander) by soclab levels import-compas --units {units}.\n"
        "# Stochastic drift of the original is written out as short uniform zones (purple marker).\n"
    )
    tmp = dest.with_suffix(dest.suffix + ".tmp")
    try:
        tmp.write_text(header + tomli_w.dumps(table), encoding="utf-8")
        tmp.replace(dest)
    except OSError as exc:
        raise BadInput(f"{dest}: cannot write level file: {exc}") from None
    return level
