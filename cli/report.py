"""``soclab report [--participant CODE] [--session ID] [--include bot,model] [--include-pilot] [--out DIR] [--json] [--db URL]``.

``--participant`` and ``--session`` (an id or uuid from ``soclab db sessions``) limit
every table and figure to that participant's or that session's runs.

Only people's data (participant kind ``human``) is analysed unless ``--include``
names more kinds: ``model`` for the human-vs-model comparison, ``bot`` for the
app's scripted player (docs/design.md §7, §8). Pilot sessions (``play --pilot``)
are left out unless ``--include-pilot``.

Crashes by level × agent kind (Poisson GLM, GEE by participant), probe ratings
against shadow-model SoC (MixedLM by participant) and the end-of-trial ratings of
study runs, people next to the model (MixedLM ``rating ~ crash + drift +
input_noise + level`` by participant), as tables and plots in ``--out``
(default ``report``); see :mod:`analysis.report.recorded` for every statistical choice.
"""

from __future__ import annotations

import argparse
from typing import Any

from soclab.common.cliutil import add_db_argument, output_dir, print_json


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("report", help="statistics and plots of the recorded data")
    p.add_argument(
        "--participant",
        metavar="CODE",
        default=None,
        help="only this participant's runs (of whatever kind: a bot's code reports the bot)",
    )
    p.add_argument(
        "--session",
        metavar="ID",
        default=None,
        help="only this session's runs: its id or uuid (soclab db sessions)",
    )
    p.add_argument(
        "--include",
        metavar="KINDS",
        default="",
        help="participant kinds analysed besides human, comma-separated: bot,model",
    )
    p.add_argument(
        "--include-pilot",
        action="store_true",
        help="also analyse pilot sessions (play --pilot), which are left out by default",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        type=output_dir("--out"),
        default="report",
        help="report directory (report)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document")
    add_db_argument(p)
    p.set_defaults(func=handler)


def _line(name: str, res: dict[str, Any]) -> str:
    if res.get("estimated"):
        return f"  {name}: estimated ({res.get('formula') or res.get('model')})"
    return f"  {name}: not estimated — {res.get('why')}"


def _study_line(kind: str, res: dict[str, Any]) -> str:
    if not res.get("estimated"):
        return f"    {kind}: not estimated — {res.get('why')}"
    coef = ", ".join(
        f"{t} {c['estimate']:+.2f} [{c['ci_low']:+.2f}, {c['ci_high']:+.2f}]"
        for t, c in res["coef"].items()
        if not t.startswith(("Intercept", "level["))
    )
    missing = "; ".join(f"{t}: {why}" for t, why in res.get("not_estimable", {}).items())
    line = f"    {kind}: {res['n_ratings']} ratings, {res['n_participants']} participants: {coef}"
    line += f" (not estimable: {missing})" if missing else ""
    return line + "".join(f"; {note}" for note in res.get("notes", []))


def handler(args: argparse.Namespace) -> int:
    from soclab.analysis.report.recorded import build_report

    include = [k for k in args.include.split(",") if k.strip()]
    from soclab.cli.database import open_db, open_simulations_if_any

    db = open_db(args)
    doc = build_report(
        db,
        args.out,
        args.participant,
        include,
        open_simulations_if_any(args, db),
        include_pilot=args.include_pilot,
        session=args.session,
    )
    if args.json:
        print_json(doc)
        return 0
    scope = f" of {args.participant}" if args.participant else ""
    if doc["sessions"] is not None and (args.session or len(doc["sessions"]) == 1):
        scope += f" (session {', '.join(map(str, doc['sessions']))})"
    print(
        f"report{scope} in {doc['out']}: {doc['crashes']['n_runs']} runs of "
        f"{'/'.join(doc['kinds'])}, {doc['ratings']['n_pairs']} rating/model pairs"
    )
    for key in ("glm", "glm_main_effects", "gee"):
        if key in doc["crashes"]:
            print(_line(f"crashes {key}", doc["crashes"][key]))
    print(_line("ratings mixedlm", doc["ratings"]["mixedlm"]))
    study = doc["study_ratings"]
    print(f"  study end-of-trial ratings: {study['n_ratings']} ({study['formula']})")
    for kind, res in study["by_kind"].items():
        print(_study_line(kind, res))
    for f in doc["files"]:
        print(f"  wrote {f}")
    return 0
