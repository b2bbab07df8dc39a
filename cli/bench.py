"""``soclab bench``: the performance targets of docs/design.md §9, measured.

Each layer contributes a ``bench_*`` function returning a flat dict of figures;
this command runs those that exist and prints them (one JSON document with
``--json``; a progress bar over the benches on a terminal). Benchmarks, not timed
tests: nothing here fails a build. SIGTERM stops it like Ctrl-C (common/signals.py).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from soclab.common import progress
from soclab.common.cliutil import print_json
from soclab.common.clock import TICK_HZ
from soclab.common.errors import BadInput


def bench_engine(
    n_ships: int = 1000, level_id: str = "a_cone_marked_light", repeats: int = 3
) -> dict:
    """Engine throughput for a batch of ships over a whole paper level (target 2e6 ship-ticks/s)."""
    from soclab.levels.engine import Engine
    from soclab.levels.registry import load_level

    level = load_level(level_id)
    rng = np.random.Generator(np.random.PCG64(12345))
    best_step, best_obs = 0.0, 0.0
    for _ in range(repeats):
        engine = Engine(level, n_ships)
        engine.reset(list(range(n_ships)))
        actions = rng.integers(-1, 2, size=(int(level.duration * TICK_HZ) + 10, n_ships))
        t0 = time.perf_counter()
        ticks = 0
        while not engine.done.all():
            engine.step(actions[ticks])
            ticks += 1
        dt = time.perf_counter() - t0
        best_step = max(best_step, ticks * n_ships / dt)
        engine = Engine(level, n_ships)
        engine.reset(list(range(n_ships)))
        t0 = time.perf_counter()
        ticks = 0
        while not engine.done.all():
            engine.step(actions[ticks])
            engine.observe()
            ticks += 1
        dt = time.perf_counter() - t0
        best_obs = max(best_obs, ticks * n_ships / dt)
    return {
        "engine_batch": n_ships,
        "engine_level": level_id,
        "engine_ship_ticks_per_s": round(best_step),
        "engine_ship_ticks_per_s_with_observe": round(best_obs),
        "engine_target_ship_ticks_per_s": 2_000_000,
    }


def benches() -> dict[str, Callable[[], dict]]:
    """Each layer's benchmark by name, in data-flow order (imported when the command runs)."""
    from soclab.analysis.fit.bench import bench_fit
    from soclab.analysis.paper.bench import bench_paper
    from soclab.data.bench import bench_recorder
    from soclab.experiment.app_bench import bench_app
    from soclab.model.bench import bench_model

    return {
        "engine": bench_engine,
        "recorder": bench_recorder,
        "model": bench_model,
        "app": bench_app,
        "paper": bench_paper,
        "fit": bench_fit,
    }


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure the performance targets (docs/design.md §9)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument(
        "--only",
        default=None,
        help="comma-separated bench names (engine, recorder, model, app, paper, fit)",
    )
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    table = benches()
    names = list(table)
    wanted = set(args.only.split(",")) if args.only else None
    unknown = sorted((wanted or set()) - set(names))
    if unknown:
        raise BadInput(
            f"--only {args.only!r}: unknown bench {unknown[0]!r}; use {', '.join(names)}"
        )
    results: dict = {}
    chosen = [n for n in names if wanted is None or n in wanted]
    with progress.bar(progress.wanted(args.json), total=len(chosen), unit="bench") as bar:
        for name in chosen:
            bar.set_description(f"bench: {name}")
            results.update(table[name]())
            bar.update()
    if args.json:
        print_json(results)
    else:
        for key, value in results.items():
            print(f"{key:<44} {value}")
    return 0
