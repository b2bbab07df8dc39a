"""``soclab replay``: re-simulate a recorded run, let the model play it, or shadow it (docs/design.md §7, §8).

    soclab replay RUN_ID [--level FILE] [--render DIR [--every K]]
                  [--model | --shadow] [--baseline | --k K --threshold T] [--into-participants-db]
                  [--json] [--db URL]

* default — exact re-simulation from the run's level, seed and logged inputs,
  verified against the stored frames by checksum (see :mod:`analysis.replay.verify`);
* ``--model`` — the model (``--k``/``--threshold``, 0.5 each when not given, or
  ``--baseline``) plays the same level with the same seed; recorded as a model session linked to the run, and
  compared side by side (crashes, strategy changes, mean SoC);
* ``--shadow`` — the run's inputs go through the model's SCL/CCL as its own; LL/HL
  SoC along the trajectory are recorded as a shadow model session and set against
  the probe ratings. Parameters: ``--k``/``--threshold`` or ``--baseline``, else the
  run's own model parameters (model runs), else the participant's latest fit, else
  K = T = 0.5;
* ``--render DIR`` — PNG frames every ``--every`` ticks with the inputs and, where
  there are any, SoC traces, and a video when the optional extra ``video`` is
  installed (``pip install "soclab[video]"``) or ffmpeg is on the PATH; otherwise
  it says how to get one.

The run is read from the participants' database; model and shadow runs are recorded
in the simulations' database (:mod:`data.database`), in the participants' one only
with ``--db URL`` (both are that database) or ``--into-participants-db``.

Exit status: 0 verified, 1 the run is not whole or the replay differs from the
recording (the message names the missing frames, or the first differing tick and
column), 2 bad input (also a database that is corrupt or was altered by hand).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

import numpy as np
from soclab.cli.database import add_into_participants_option
from soclab.common.cliutil import (
    MAX_ROW_ID,
    add_db_argument,
    add_model_options,
    model_options_given,
    output_dir,
    positive_int,
    print_json,
    renamed_value,
)
from soclab.common.errors import BadInput

if TYPE_CHECKING:
    from soclab.data.database import Database


def add_parser(subparsers: Any) -> None:
    """Register ``replay`` on the soclab command line."""
    p = subparsers.add_parser(
        "replay",
        help="re-simulate a recorded run exactly, let the model play it, or shadow it",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument(
        "run_id",
        metavar="RUN_ID",
        type=positive_int("RUN_ID", MAX_ROW_ID),
        help="id of the recorded run",
    )
    p.add_argument(
        "--level", metavar="FILE", default=None, help="level file (for non-bundled levels)"
    )
    p.add_argument(
        "--render",
        metavar="DIR",
        type=output_dir("--render"),
        default=None,
        help="write PNG frames (and a video) here",
    )
    p.add_argument(
        "--every",
        type=positive_int("--every", 10**6),
        default=6,
        help="render every K-th tick (default 6)",
    )
    p.add_argument("--no-video", action="store_true", help="PNG frames only")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--model",
        nargs="?",
        const=True,
        default=False,
        type=renamed_value("--model", "--model --k K --threshold T"),
        help="the model plays the run's level with its seed",
    )
    mode.add_argument(
        "--shadow", action="store_true", help="feed the run's inputs through the model"
    )
    add_model_options(p, applies="with --model or --shadow")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    add_db_argument(p)
    add_into_participants_option(p)
    p.set_defaults(func=handler)


def _participant_side(run) -> dict[str, Any]:
    from soclab.analysis.replay.verify import run_measures

    side = run_measures(run.inputs, run.frames["crash"])
    probes = run.probes
    mine = (
        probes[probes["respondent"] == ("model" if run.participant_kind == "model" else "human")]
        if len(probes)
        else probes
    )
    side["mean_probe_rating"] = float(mine["rating"].mean()) if len(mine) else None
    side["ticks"] = run.n_ticks
    if len(run.model_frames):
        side["mean_ll_soc"] = float(run.model_frames["ll_soc"].mean())
        hl = run.model_frames["hl_soc"]
        side["mean_hl_soc"] = None if hl.isna().all() else float(hl.mean())
    return side


def handler(args: argparse.Namespace) -> int:
    """Verify the run; then model / shadow / render as asked; print and record."""
    from soclab.analysis.replay import recorded
    from soclab.analysis.replay import verify as replay

    if model_options_given(args) and not (args.model or args.shadow):
        raise BadInput("replay: --k, --threshold and --baseline apply to --model or --shadow")
    from soclab.cli.database import open_db

    db = open_db(args)  # the participants' database (or --db): the run replayed is there
    run = recorded.load_run(args.run_id, db)
    level = recorded.resolve_level(run, args.level)
    check = replay.verify_run(run, level, raise_on_mismatch=False)
    doc: dict[str, Any] = {
        "run_id": run.run_id,
        "participant": run.participant_code,
        "participant_kind": run.participant_kind,
        "replay": check.as_dict(),
    }
    if not check.verified:
        if args.json:
            print_json(doc)
        sys.stderr.write(f"soclab: error: {check.mismatch['message']}\n")
        return 1

    traces_for_render = None
    if len(run.model_frames):
        traces_for_render = {
            "ll_soc": run.model_frames["ll_soc"].to_numpy(dtype=float),
            "hl_soc": run.model_frames["hl_soc"].to_numpy(dtype=float),
        }
    target = _target(args, db) if args.model or args.shadow else None
    if args.model:
        doc["model"] = _model_mode(args, run, level, target, _source(db, target))
    if args.shadow:
        doc["shadow"], traces_for_render = _shadow_mode(args, run, level, db, target)
    if args.render:
        from soclab.analysis.replay.render import render_run

        label = f"run {run.run_id} {run.participant_code}"
        doc["render"] = render_run(
            level,
            run.frames,
            args.render,
            every=args.every,
            traces=traces_for_render,
            label=label,
            video=not args.no_video,
        )
    if args.json:
        print_json(doc)
        return 0
    _print_text(doc)
    return 0


def model_label(params) -> str:
    """How a run's model is named on its rendered frames."""
    if not params.uses_ccl:
        return "baseline model"
    k = "dynamic" if params.dynamic_k else f"{params.k:g}"
    return f"model K={k} T={params.threshold:g}"


def _target(args: argparse.Namespace, db: Database) -> Database:
    """Where model and shadow runs are recorded: the simulations' database, unless an
    explicit ``--db`` or ``--into-participants-db`` says the participants' one."""
    from soclab.cli.database import SIMULATIONS, open_db

    if getattr(args, "db", None) or args.into_participants_db:
        return db
    target = open_db(args, purpose=SIMULATIONS, write=True)
    return db if target.url == db.url else target  # a project file may name one for both


def _source(db: Database, target: Database | None) -> str | None:
    """The replayed run's database, stored with a model/shadow run recorded elsewhere."""
    return None if target is None or target is db else db.display_url


def _model_mode(args, run, level, db, source) -> dict[str, Any]:
    from soclab.analysis.replay import render as replay_render
    from soclab.analysis.replay import shadow as replay_shadow
    from soclab.analysis.replay import verify as replay
    from soclab.data.recorder import Recorder
    from soclab.model.params_input import params_from_options

    params = params_from_options(args.k, args.threshold, args.baseline)
    result = replay_shadow.model_on_run(level, run.seed, params)
    with Recorder(db) as rec:
        model_run_id = replay_shadow.record_model_on_run(rec, level, run, result, source)
    n = int(result.ticks[0])
    model_side = replay.run_measures(result.frames["input"][:n, 0], result.frames["crash"][:n, 0])
    model_side.update(
        {
            "ticks": n,
            "strategy_selections": int(result.strategy_selections[0]),
            "mean_ll_soc": float(result.mean_ll_soc[0]),
            "mean_hl_soc": float(result.mean_hl_soc[0]),
            "mean_probe_rating": float(np.mean([p["rating"] for p in result.probes[0]]))
            if result.probes[0]
            else None,
        }
    )
    if args.render:
        from pathlib import Path

        from soclab.experiment.rows import stacked_frame_columns

        frames = stacked_frame_columns(result.frames, n, 0)
        traces = {k2: result.traces[k2][:n, 0] for k2 in ("ll_soc", "hl_soc")}
        replay_render.render_run(
            level,
            frames,
            Path(args.render) / "model",
            every=args.every,
            traces=traces,
            label=model_label(params),
            video=not args.no_video,
        )
    return {
        "params": {"variant": params.variant, "k": params.k, "threshold": params.threshold},
        "model_run_id": model_run_id,
        "same_seed": run.seed,
        "side_by_side": {"participant": _participant_side(run), "model": model_side},
    }


def _shadow_mode(args, run, level, db, target):
    from soclab.analysis.replay import shadow as replay_shadow
    from soclab.data.columns import frames_checksum
    from soclab.data.recorder import Recorder
    from soclab.model.params_input import params_from_options

    if model_options_given(args):
        params = params_from_options(args.k, args.threshold, args.baseline)
        source = "the command line"
    else:
        params, source = replay_shadow.shadow_params_for(run, db)
    scale = str(run.probes["scale"].iloc[0]) if len(run.probes) else "1-7"
    result = replay_shadow.shadow_run(
        level, run.seed, run.inputs, params, probes=replay_shadow.run_probes(run), probe_scale=scale
    )
    if frames_checksum(result.frames) != frames_checksum(run.frames):
        raise RuntimeError("shadow replay left the recorded trajectory (engine nondeterminism?)")
    with Recorder(target) as rec:
        shadow_run_id = replay_shadow.record_shadow(rec, level, run, result, _source(db, target))
    doc = {
        "params": {"variant": params.variant, "k": params.k, "threshold": params.threshold},
        "params_source": source,
        "shadow_run_id": shadow_run_id,
        "summary": result.summary(),
        "probes": replay_shadow.probe_comparison(run, result),
    }
    return doc, {"ll_soc": result.traces["ll_soc"], "hl_soc": result.traces["hl_soc"]}


def _print_text(doc: dict[str, Any]) -> None:
    r = doc["replay"]
    whole = (
        f"all {r['n_frames_recorded']} recorded frames present, checksum as stored"
        if r.get("checksum_stored")
        else "no checksum stored with this run"
    )
    print(
        f"run {doc['run_id']} ({doc['participant']}, {doc['participant_kind']}) on {r['level_id']}: "
        f"{r['n_ticks']} ticks re-simulated bit-exactly ({whole}); checksum "
        f"{r['checksum_replayed'][:16]}… ({r['checksum_scheme']})"
    )
    if "model" in doc:
        m = doc["model"]
        print(
            f"model K={m['params']['k']:g} T={m['params']['threshold']:g} recorded as run {m['model_run_id']}"
        )
        sides = m["side_by_side"]
        keys = ("crashes", "strategy_changes", "mean_probe_rating", "mean_ll_soc", "mean_hl_soc")
        print(f"{'':<20}{'participant':>14}{'model':>14}")
        for key in keys:
            vals = [sides[s].get(key) for s in ("participant", "model")]
            cells = [
                "-" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v)) for v in vals
            ]
            print(f"{key:<20}{cells[0]:>14}{cells[1]:>14}")
    if "shadow" in doc:
        s = doc["shadow"]
        sm = s["summary"]
        hl = "-" if sm["mean_hl_soc"] is None else f"{sm['mean_hl_soc']:.3f}"
        print(
            f"shadow ({s['params_source']}) recorded as run {s['shadow_run_id']}: mean LL SoC "
            f"{sm['mean_ll_soc']:.3f}, HL SoC {hl}; the model would have pressed the same key on "
            f"{100 * sm['agreement_with_own_choice']:.1f}% of ticks"
        )
        for p in s["probes"]:
            hl = "-" if p["model_hl_soc"] is None else f"{p['model_hl_soc']:.2f}"
            mr = "-" if p["model_rating"] is None else f"{p['model_rating']:g}"
            print(
                f"  probe {p['probe']:<12} tick {p['tick']:>5}: rating {p['rating']:g} ({p['scale']}) "
                f"| model {mr}, LL {p['model_ll_soc'] if p['model_ll_soc'] is None else round(p['model_ll_soc'], 2)}, HL {hl}"
            )
    if "render" in doc:
        rd = doc["render"]
        print(
            f"rendered {rd['png_frames']} PNG frames to {rd['dir']}; video: {rd['video'] or rd.get('video_note')}"
        )
