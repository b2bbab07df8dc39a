"""``soclab levels``: list, check, import and screenshot levels."""

from __future__ import annotations

import argparse
from pathlib import Path

from soclab.common.cliutil import output_dir, output_file_or_dir, print_json, real_number
from soclab.common.errors import BadInput

#: Smallest and largest ``screenshot --scale``: a view must have pixels, and fit in memory.
SCREENSHOT_SCALE = (0.1, 8.0)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("levels", help="list, check, import and screenshot levels")
    lsub = p.add_subparsers(dest="levels_command", metavar="ACTION")
    lsub.required = True

    ls = lsub.add_parser("list", help="the bundled levels with ids, aliases and durations")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)

    chk = lsub.add_parser("check", help="validate level files; exit 2 on the first bad one")
    chk.add_argument("files", nargs="+", metavar="FILE")
    chk.set_defaults(func=cmd_check)

    imp = lsub.add_parser(
        "import-compas", help="convert an original COMPAS level (JSON) to our format"
    )
    imp.add_argument("file", metavar="FILE.json")
    imp.add_argument(
        "-o",
        "--out",
        required=True,
        type=output_file_or_dir("-o/--out"),
        help="output .toml file or directory",
    )
    imp.add_argument(
        "--units",
        default="per-frame",
        choices=["per-frame", "per-second"],
        help="units of speed, input and drift in the file (default per-frame at 60 fps)",
    )
    imp.add_argument(
        "--with-input-noise", action="store_true", help="turn the file's input noise on"
    )
    imp.set_defaults(func=cmd_import)

    shot = lsub.add_parser("screenshot", help="headless PNG views of levels")
    shot.add_argument(
        "levels",
        nargs="*",
        metavar="LEVEL",
        help="ids, aliases or files (default: the six paper levels)",
    )
    shot.add_argument(
        "--out",
        default="docs/levels",
        type=output_dir("--out"),
        help="output directory (default docs/levels)",
    )
    shot.add_argument(
        "--at",
        type=real_number("--at", 0.0),
        default=None,
        help="ship y of the view, 0 .. the level's length (default: the most telling view)",
    )
    shot.add_argument(
        "--scale",
        type=real_number("--scale", *SCREENSHOT_SCALE),
        default=1.0,
        help=f"pixels per level unit, {SCREENSHOT_SCALE[0]:g}..{SCREENSHOT_SCALE[1]:g} (default 1)",
    )
    shot.set_defaults(func=cmd_screenshot)


def cmd_list(args: argparse.Namespace) -> int:
    from soclab.levels.registry import PAPER_LEVELS, bundled_levels

    rows = [
        {
            "id": lv.id,
            "aliases": list(lv.aliases),
            "paper": lv.id in PAPER_LEVELS,
            "title": lv.title,
            "duration_s": round(lv.duration, 1),
            "content_hash": lv.content_hash,
        }
        for lv in bundled_levels().values()
    ]
    if args.json:
        print_json(rows)
        return 0
    for r in rows:
        alias = ",".join(r["aliases"]) or "-"
        print(
            f"{r['id']:<26} {alias:<3} {r['duration_s']:>5.1f} s  {r['content_hash'][:12]}  {r['title']}"
        )
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from soclab.levels.format import load_level_file
    from soclab.levels.registry import check_not_bundled_id

    for f in args.files:
        level = check_not_bundled_id(load_level_file(f))
        print(
            f"{f}: ok ({level.id} v{level.version}, {level.duration:.1f} s, hash {level.content_hash[:12]})"
        )
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from soclab.levels.compas import import_compas

    out = Path(args.out)
    if out.suffix != ".toml" and not out.is_dir():
        raise BadInput(f"-o {args.out}: expected an existing directory or a .toml file name")
    level = import_compas(args.file, out, units=args.units, with_input_noise=args.with_input_noise)
    dest = out / f"{level.id}.toml" if out.is_dir() else out
    print(
        f"{args.file} -> {dest} ({level.id}, {level.duration:.1f} s, {len(level.drift)} drift zones, {len(level.obstacles)} obstacles)"
    )
    return 0


def cmd_screenshot(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    # The command line is the layer that may wire an agent into a levels tool: the
    # screenshot's ship is steered by the look-ahead bot, injected here.
    from soclab.experiment.bot import LookAheadBot
    from soclab.levels.registry import PAPER_LEVELS, load_level
    from soclab.levels.screenshot import screenshot

    levels = [load_level(name) for name in args.levels or PAPER_LEVELS]
    for level in levels:  # every level checked before the first picture is taken
        if args.at is not None and args.at > level.length:
            raise BadInput(
                f"--at {args.at:g}: beyond the end of level {level.id} (length {level.length:g})"
            )
    for level in levels:
        path = screenshot(
            level,
            Path(args.out) / f"{level.id}.png",
            LookAheadBot(1).act,
            at_y=args.at,
            scale=args.scale,
        )
        print(path)
    return 0
