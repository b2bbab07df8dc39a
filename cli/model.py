"""``soclab simulate``: run the model on a level and report per-run outcomes (design §8).

    soclab simulate --level ID [--baseline | --k K --threshold T] [--seeds N] [--json]
                    [--record [--into-participants-db] | --db URL]
    soclab simulate --study FILE [--baseline | --k K --threshold T] [--participant CODE]
                    [--session N] [--json] [--record [--into-participants-db] | --db URL]

Prints per run: crashes, strategy selections and mean LL / HL SoC (one JSON
document with ``--json``). With ``--record`` (or a database named by ``--db URL``
before or after the command), every run is recorded through
:class:`data.recorder.Recorder`: a model session per parameter set, frames, model
internals, events and probe answers. ``--record`` goes to the simulations' database
(:mod:`data.database`), the participants' one only with ``--into-participants-db``.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

import numpy as np
from soclab.cli.database import add_into_participants_option, open_db, simulation_purpose
from soclab.common.cliutil import add_model_options, positive_int, seed_int, whole_number
from soclab.common.errors import BadInput

if TYPE_CHECKING:
    from soclab.data.database import Database
    from soclab.model.params import ModelParams

#: Most runs one ``simulate`` makes: they are simulated as one batch in memory.
MAX_SEEDS = 10_000
#: Most runs when recording: then every run's frames and model traces are held in
#: memory until they are written (measured: about 0.33 GB per 1000 runs of level a).
MAX_RECORDED_SEEDS = 1000


def run_seeds(master: int, n: int) -> list[int]:
    """Per-run seeds derived from a master seed: SeedSequence([master, run]) as 63-bit ints."""
    out = []
    for i in range(n):
        state = np.random.SeedSequence([master, i]).generate_state(1, np.uint64)[0]
        out.append(int(state >> np.uint64(1)))
    return out


def add_parser(subparsers: Any) -> None:
    """Register ``simulate`` on the soclab command line."""
    p = subparsers.add_parser(
        "simulate",
        help="run the SoC model on a level",
        description="Run the SoC model (Kahl et al. 2021) on one level, one run per seed.",
    )
    p.add_argument("--level", default=None, help="level id, alias (a..f) or TOML path")
    p.add_argument(
        "--study",
        default=None,
        metavar="FILE",
        help="play a study file (or a bundled one: paper, factorial) with a participant's seeds",
    )
    p.add_argument(
        "--participant",
        default="P001",
        metavar="CODE",
        help="with --study: the participant whose trials and seeds to meet (P001)",
    )
    p.add_argument(
        "--session",
        type=whole_number("--session", 0, 1_000_000),
        default=0,
        metavar="N",
        help="with --study: the participant's session number, from 0 (default 0)",
    )
    add_model_options(p)
    p.add_argument(
        "--seeds",
        type=positive_int("--seeds", MAX_SEEDS),
        default=20,
        help=f"number of runs, 1..{MAX_SEEDS} (default 20)",
    )
    p.add_argument(
        "--master-seed",
        type=seed_int("--master-seed"),
        default=None,
        help="master seed the run seeds derive from, 0..2**63-1 (default 0; a study's own)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument(
        "--db", metavar="URL", default=argparse.SUPPRESS, help="record the runs in this database"
    )
    p.add_argument(
        "--record",
        action="store_true",
        help="record the runs in the simulations' database (see soclab db --simulations)",
    )
    add_into_participants_option(p)
    p.set_defaults(func=handler, checks=(check_options,))


def recording(args: argparse.Namespace) -> bool:
    """Whether the runs are recorded: ``--record``, ``--into-participants-db`` or ``--db``."""
    return bool(
        getattr(args, "db", None)
        or getattr(args, "record", False)
        or getattr(args, "into_participants_db", False)
    )


def open_target(args: argparse.Namespace) -> Database | None:
    """The database the runs go to (opened and announced now), or None when not recording."""
    if not recording(args):
        return None
    return open_db(args, purpose=simulation_purpose(args), write=True)


def check_options(args: argparse.Namespace) -> None:
    """Checks of options together, run before any work (cli/main.py calls them)."""
    if recording(args) and args.seeds > MAX_RECORDED_SEEDS:
        raise BadInput(
            f"--seeds {args.seeds}: at most {MAX_RECORDED_SEEDS} runs are recorded at once "
            "(run several commands with different --master-seed)"
        )
    params_from_args(args)  # --baseline with --k or --threshold is one line, before any work


def params_from_args(args: argparse.Namespace) -> ModelParams:
    """The baseline, or the full model with --k/--threshold (0.5 each when not given)."""
    from soclab.model.params_input import params_from_options

    return params_from_options(args.k, args.threshold, args.baseline)


def handler(args: argparse.Namespace) -> int:
    """Run the simulation, print the outcome, record it when a database is named."""
    if (args.study is None) == (args.level is None):
        raise BadInput("simulate: give exactly one of --level ID or --study FILE")
    if args.study is not None:
        return study_handler(args)
    from soclab.levels.registry import load_level
    from soclab.model.simulation import simulate

    params = params_from_args(args)
    level = load_level(args.level)
    db = open_target(args)  # a bad address fails before the simulation
    if args.master_seed is None:
        args.master_seed = 0
    seeds = run_seeds(args.master_seed, args.seeds)
    result = simulate(
        level, params, seeds, record_internals=db is not None, record_frames=db is not None
    )
    runs = result.summary()
    run_ids: list[int] = []
    if db is not None:
        run_ids = record(db, level, result, args.master_seed)
    doc = {
        "level": level.id,
        "level_hash": level.content_hash,
        "params": params.to_dict(),
        "master_seed": args.master_seed,
        "runs": runs,
        "mean": {
            "crashes": float(np.mean(result.crashes)),
            "strategy_selections": float(np.mean(result.strategy_selections)),
            "ll_soc": float(np.mean(result.mean_ll_soc)),
            "hl_soc": None if params.variant == "baseline" else float(np.mean(result.mean_hl_soc)),
        },
        "recorded_run_ids": run_ids,
    }
    if args.json:
        from soclab.common.cliutil import print_json

        print_json(doc)
        return 0
    label = (
        "baseline (SCL only, dynamic K)"
        if args.baseline
        else f"full model K={params.k} threshold={params.threshold}"
    )
    print(f"{level.id}: {label}, {len(seeds)} runs")
    print(
        f"{'run':>4} {'seed':>20} {'crashes':>7} {'selections':>10} {'LL SoC':>7} {'HL SoC':>7}  strategies"
    )
    for i, r in enumerate(runs):
        hl = "-" if r["mean_hl_soc"] is None else f"{r['mean_hl_soc']:.3f}"
        strat = " ".join(r["strategies"]) or "-"
        print(
            f"{i:>4} {r['seed']:>20} {r['crashes']:>7} {r['strategy_selections']:>10} "
            f"{r['mean_ll_soc']:>7.3f} {hl:>7}  {strat}"
        )
    m = doc["mean"]
    hl = "-" if m["hl_soc"] is None else f"{m['hl_soc']:.3f}"
    print(
        f"mean: crashes {m['crashes']:.2f}, selections {m['strategy_selections']:.2f}, "
        f"LL SoC {m['ll_soc']:.3f}, HL SoC {hl}"
    )
    if run_ids:
        print(f"recorded runs {run_ids[0]}..{run_ids[-1]}")
    return 0


def study_handler(args: argparse.Namespace) -> int:
    """``--study``: the model plays every trial of a participant, with that participant's seeds."""
    from soclab.levels.study import expand, load_study
    from soclab.model.study_run import simulate_trials

    params = params_from_args(args)
    study = load_study(args.study)
    master = args.master_seed if args.master_seed is not None else study.spec.study.master_seed
    trials = expand(study, args.participant, session=args.session, master=master)
    db = open_target(args)  # a bad address fails before minutes of simulation
    runs = simulate_trials(
        trials,
        params,
        probe_scale=study.spec.study.scale,
        record_internals=db is not None,
        record_frames=db is not None,
    )
    rows = [r.row() for r in runs]
    run_ids = record_study(db, study, args, master, params, runs) if db is not None else []
    doc = {
        "study": study.id,
        "study_file": study.source,
        "participant": args.participant,
        "session": args.session,
        "master_seed": master,
        "params": params.to_dict(),
        "trials": rows,
        "recorded_run_ids": run_ids,
    }
    if args.json:
        from soclab.common.cliutil import print_json

        print_json(doc)
        return 0
    print(
        f"{study.id}: {len(rows)} trials as participant {args.participant}, session "
        f"{args.session}, master seed {master}; {params.variant} K={params.k} "
        f"threshold={params.threshold}"
    )
    print(
        f"{'#':>3} {'level':<24} {'conditions':<30} {'seed':>20} {'crashes':>7} "
        f"{'LL SoC':>6} {'HL SoC':>6}  ratings"
    )
    for r in rows:
        cond = " ".join(f"{k}={v}" for k, v in r["conditions"].items()) or "-"
        hl = "-" if r["mean_hl_soc"] is None else f"{r['mean_hl_soc']:.3f}"
        ratings = " ".join(f"{p['rating']:g}" for p in r["probes"]) or "-"
        print(
            f"{r['trial']:>3} {r['level']:<24} {cond:<30} {r['seed']:>20} {r['crashes']:>7} "
            f"{r['mean_ll_soc']:>6.3f} {hl:>6}  {ratings}"
        )
    if run_ids:
        print(f"recorded runs {run_ids[0]}..{run_ids[-1]} (one model session)")
    return 0


def record_study(
    db: Database, study, args: argparse.Namespace, master: int, params, runs
) -> list[int]:
    """Record the study's trials as one model session, stored as the app stores a session.

    The session config holds the study, its trials and every trial level's text (so
    ``soclab replay`` rebuilds each) in the form ``soclab play --study`` writes;
    each run's summary holds its trial's block and conditions (``soclab report``).
    """
    from soclab.data.recorder import Recorder
    from soclab.experiment.model_recording import record_study as store
    from soclab.experiment.study_plan import run_meta, study_config

    trials = [r.trial for r in runs]
    config = study_config(study, args.participant, args.session, master, trials, None)
    config |= {"command": "simulate --study", "seeds": [t.seed for t in trials]}
    meta = [run_meta(study.id, t) for t in config["study"]["trials"]]
    with Recorder(db) as rec:
        return store(rec, runs, params, config=config, master_seed=master, run_meta=meta)


def record(db: Database, level, result, master_seed: int) -> list[int]:
    """Record a simulation's runs in ``db`` (see experiment.model_recording)."""
    from soclab.data.recorder import Recorder
    from soclab.experiment.model_recording import record_simulation

    with Recorder(db) as rec:
        return record_simulation(
            rec, level, result, master_seed=master_seed, config={"command": "simulate"}
        )
