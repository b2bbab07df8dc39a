"""``soclab bench``: the performance targets of docs/design.md §9, measured.

Each layer contributes a ``bench_*`` function returning a flat dict of figures;
this command runs those that exist and prints them (one JSON document with
``--json``; a progress bar over the benches on a terminal). Benchmarks, not timed
tests: nothing here fails a build. SIGTERM stops it like Ctrl-C (common/signals.py).
"""

from __future__ import annotations

import argparse
import importlib
import time

import numpy as np
from soclab.common import progress
from soclab.common.cliutil import print_json
from soclab.common.errors import BadInput

#: (module, function) of each layer's benchmark, in data-flow order.
BENCHES = (
    ("soclab.experiment.bench", "bench_engine"),
    ("soclab.data.bench", "bench_recorder"),
    ("soclab.model.bench", "bench_model"),
    ("soclab.experiment.app_bench", "bench_app"),
    ("soclab.analysis.paper_bench", "bench_paper"),
    ("soclab.analysis.fit_bench", "bench_fit"),
)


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
        actions = rng.integers(-1, 2, size=(int(level.duration * 60) + 10, n_ships))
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
    names = [func.removeprefix("bench_") for _, func in BENCHES]
    wanted = set(args.only.split(",")) if args.only else None
    unknown = sorted((wanted or set()) - set(names))
    if unknown:
        raise BadInput(
            f"--only {args.only!r}: unknown bench {unknown[0]!r}; use {', '.join(names)}"
        )
    results: dict = {}
    skipped: list[str] = []
    chosen = [(m, f) for m, f in BENCHES if wanted is None or f.removeprefix("bench_") in wanted]
    with progress.bar(progress.wanted(args.json), total=len(chosen), unit="bench") as bar:
        for module_name, func_name in chosen:
            short = func_name.removeprefix("bench_")
            bar.set_description(f"bench: {short}")
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name and module_name.startswith(exc.name):
                    skipped.append(short)
                    bar.update()
                    continue
                raise
            results.update(getattr(module, func_name)())
            bar.update()
    results["not_available"] = skipped
    if args.json:
        print_json(results)
    else:
        for key, value in results.items():
            print(f"{key:<44} {value}")
    return 0
