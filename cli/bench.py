"""``soclab bench``: the performance targets of docs/design.md §9, measured.

Each layer contributes a ``bench_*`` function returning a flat dict of figures;
this command runs those that exist and prints a table of each target of
docs/design.md §9 with what was measured and whether it was met (:data:`TARGETS`),
then the other figures. ``--json`` prints one document: every figure, and for each
target a ``*_pass`` field. A progress bar runs over the benches on a terminal.
Benchmarks, not timed tests: nothing here fails a build. SIGTERM stops it like
Ctrl-C (common/signals.py).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Target:
    """One performance target: the figure measured, the figure that is its target."""

    name: str  # the verdict is stored as ``{name}_pass``
    what: str
    measured: str
    target: str
    at_least: bool  # True: measured >= target; False: measured <= target
    unit: str


#: The targets of docs/design.md §9, by the keys the benches return.
TARGETS = (
    Target("engine", "engine, batch of 1000 ships", "engine_ship_ticks_per_s",
           "engine_target_ship_ticks_per_s", True, "ship-ticks/s"),
    Target("recorder_tick", "recording, mean cost per tick", "recorder_tick_mean_ms",
           "recorder_tick_target_ms", False, "ms"),
    Target("recorder_bulk", "recording, bulk insert", "recorder_bulk_frames_per_s",
           "recorder_bulk_target_frames_per_s", True, "frames/s"),
    Target("model_single", "model, one agent", "model_single_realtime_x",
           "model_single_target_x", True, "x real time"),
    Target("model_batch", "model, batch of 1000 agents", "model_batch_level_runs_per_s",
           "model_batch_target_runs_per_s", True, "level-runs/s"),
    Target("app", "app, frames dropped while recording", "app_dropped_percent",
           "app_dropped_target_percent", False, "%"),
    Target("paper", "paper study, whole", "paper_total_seconds", "paper_target_seconds",
           False, "s"),
    Target("fit", "fit of one participant", "fit_seconds_one_participant",
           "fit_target_seconds", False, "s"),
    Target("fit_study", "fit, factorial study / paper levels, 36 runs each",
           "fit_study_seconds_ratio", "fit_study_target_ratio", False, "x"),
    Target("fit_ratings", "fit with ratings, factorial study, 36 trials", "fit_ratings_seconds",
           "fit_ratings_target_seconds", False, "s"),
)  # fmt: skip


def verdicts(results: dict) -> dict[str, bool]:
    """``{name}_pass`` for every target whose figure was measured."""
    out = {}
    for t in TARGETS:
        if t.measured in results and t.target in results:
            value, goal = float(results[t.measured]), float(results[t.target])
            out[f"{t.name}_pass"] = value >= goal if t.at_least else value <= goal
    return out


def number(value: object) -> str:
    """A figure as a person reads it: 2,351,234 / 0.0292 / 41.5; text as it is."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        return str(value)
    v = float(value)
    if v == int(v) and abs(v) >= 1000 or isinstance(value, int | np.integer):
        return f"{int(round(v)):,}"
    if abs(v) >= 100:
        return f"{v:,.0f}"
    return f"{v:.3g}"


def target_table(results: dict) -> list[str]:
    """The targets measured (what, measured, target, verdict), then every other figure."""
    passed = verdicts(results)
    rows = [("figure", "measured", "target", "verdict")]
    shown: set[str] = set()
    for t in TARGETS:
        if f"{t.name}_pass" not in passed:
            continue
        rows.append(
            (
                t.what,
                f"{number(results[t.measured])} {t.unit}",
                f"{'>=' if t.at_least else '<='} {number(results[t.target])} {t.unit}",
                "pass" if passed[f"{t.name}_pass"] else "FAIL",
            )
        )
        shown |= {t.measured, t.target}
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) if i != 1 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(r, widths, strict=True))).rstrip() for r in rows]  # fmt: skip
    others = [(k, v) for k, v in results.items() if k not in shown]
    if others:
        lines += ["", "other figures"]
        width = max(len(k) for k, _ in others)
        lines += [f"  {k:<{width}}  {number(v)}" for k, v in others]
    return lines


def benches() -> dict[str, Callable[[], dict]]:
    """Each layer's benchmark by name, in data-flow order (imported when the command runs)."""
    from soclab.analysis.fit.bench import bench_fit, bench_fit_ratings, bench_fit_study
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
        "fit_study": bench_fit_study,
        "fit_ratings": bench_fit_ratings,
    }


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure the performance targets (docs/design.md §9)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument(
        "--only",
        default=None,
        help="comma-separated bench names (engine, recorder, model, app, paper, fit, fit_study, fit_ratings)",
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
        print_json(results | verdicts(results))
    else:
        print("\n".join(target_table(results)))
    return 0
