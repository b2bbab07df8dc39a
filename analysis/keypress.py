"""Key-press statistics of a run's steering input, for people and the model alike.

The input is the per-tick key u ∈ {−1, 0, +1} (60 Hz) as recorded in a run's frames
(``data.read.frames`` / ``data.read.model_frames``: the ``input`` column) or as
``model.simulation.simulate`` traces it (``traces["input"][:, i]``;
:func:`keypress_stats_frames` takes a frames table). A **press** is a
maximal run of ticks with the same key down; a switch from one key straight to the
other ends one press and starts another. Per set of runs:

* ``presses_per_s`` — presses per second of play (all runs' presses over their time);
* ``median_s``, ``q10_s``, ``q90_s`` — quantiles of the press durations (s);
* ``short_share`` — share of presses shorter than 2 ticks (a single tick);
* ``down_share`` — share of the ticks with a key down.

:func:`keypress_table` simulates the model on the paper levels for a set of K and
prints-ready rows of these (model/NOTES.md, "Motor output").
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from soclab.analysis.strategy_steps import as_inputs, frame_inputs
from soclab.common.clock import DT

#: Presses shorter than this many ticks count as "short" (no person holds a key one tick).
SHORT_TICKS = 2


@dataclass(frozen=True)
class KeyStats:
    """Key-press statistics of a set of runs (see the module docstring)."""

    presses: int
    seconds: float
    presses_per_s: float
    median_s: float
    q10_s: float
    q90_s: float
    short_share: float
    down_share: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def press_durations(inputs: Sequence[int] | np.ndarray) -> np.ndarray:
    """Durations (ticks) of the presses of one run's input, in order."""
    u = as_inputs(inputs)[0].astype(np.int8)
    if u.size == 0:
        return np.zeros(0, dtype=np.int64)
    # boundaries of runs of equal keys; keep the runs with a key down
    edges = np.flatnonzero(np.diff(u)) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [u.size]))
    down = u[starts] != 0
    return (ends - starts)[down].astype(np.int64)


def keypress_stats(runs: Iterable[Sequence[int] | np.ndarray], dt: float = DT) -> KeyStats:
    """:class:`KeyStats` pooled over the runs' inputs (each a per-tick key array)."""
    durations, ticks, down = [], 0, 0
    for u in runs:
        arr = as_inputs(u)[0]
        durations.append(press_durations(arr))
        ticks += arr.size
        down += int(np.count_nonzero(arr))
    d = np.concatenate(durations) if durations else np.zeros(0, dtype=np.int64)
    seconds = ticks * dt
    if d.size:
        q10, med, q90 = (float(v) * dt for v in np.quantile(d, (0.1, 0.5, 0.9)))
        short = float(np.mean(d < SHORT_TICKS))
    else:
        q10 = med = q90 = short = float("nan")
    return KeyStats(
        presses=int(d.size),
        seconds=seconds,
        presses_per_s=d.size / seconds if seconds else float("nan"),
        median_s=med,
        q10_s=q10,
        q90_s=q90,
        short_share=short,
        down_share=down / ticks if ticks else float("nan"),
    )


def keypress_stats_frames(frames: Any, dt: float = DT) -> KeyStats:
    """:class:`KeyStats` of the runs in a frames table (``data.read.frames`` or
    ``data.read.model_frames``: an ``input`` column, per run ``run_id`` and ``tick``)."""
    if "run_id" in frames.columns:
        runs = [frame_inputs(g, dt)[0] for _, g in frames.groupby("run_id", sort=True)]
    else:
        runs = [frame_inputs(frames, dt)[0]]
    return keypress_stats(runs, dt)


def keypress_table(
    ks: Sequence[float] = (0.3, 0.5, 0.7),
    seeds: Sequence[int] = tuple(range(5)),
    noise: bool = True,
    threshold: float = 0.5,
    levels: Sequence[str] | None = None,
) -> list[dict[str, object]]:
    """Key-press statistics of the full model by paper level and K (one row each).

    ``noise`` False runs the noise-free model (``ModelParams.without_noise``). Each row
    holds ``level``, ``k``, ``noise`` and the fields of :class:`KeyStats`.
    """
    from soclab.levels.registry import load_level, paper_levels
    from soclab.model.params import ModelParams
    from soclab.model.simulation import simulate

    lvs = paper_levels() if levels is None else [load_level(i) for i in levels]
    rows: list[dict[str, object]] = []
    for lv in lvs:
        for k in ks:
            p = ModelParams.full(k=k, threshold=threshold)
            p = p if noise else p.without_noise()
            r = simulate(lv, p, list(seeds), record_internals=True)
            n = len(seeds)
            runs = [r.traces["input"][: r.ticks[i], i] for i in range(n)]
            rows.append({"level": lv.id, "k": k, "noise": noise, **keypress_stats(runs).as_dict()})
    return rows


def format_table(rows: Sequence[dict[str, object]]) -> str:
    """The rows of :func:`keypress_table` as a fixed-width text table."""
    head = f"{'level':<26} {'K':>4} {'noise':>5} {'/s':>5} {'med':>5} {'q10':>5} {'q90':>5} {'<2t':>5} {'down':>5}"
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['level']!s:<26} {r['k']:>4} {('on' if r['noise'] else 'off'):>5} "
            f"{r['presses_per_s']:>5.2f} {r['median_s']:>5.3f} {r['q10_s']:>5.3f} "
            f"{r['q90_s']:>5.3f} {r['short_share']:>5.3f} {r['down_share']:>5.3f}"
        )
    return "\n".join(lines)


def markdown_table(rows: Sequence[dict[str, object]]) -> str:
    """The rows of :func:`keypress_table` as a markdown table (durations in ms)."""
    lines = [
        "| level | K | noise | presses/s | median (ms) | q10 (ms) | q90 (ms) | < 2 ticks | key down |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['level']} | {r['k']:g} | {'on' if r['noise'] else 'off'} | "
            f"{r['presses_per_s']:.2f} | {1000 * r['median_s']:.0f} | {1000 * r['q10_s']:.0f} | "
            f"{1000 * r['q90_s']:.0f} | {100 * r['short_share']:.1f} % | "
            f"{100 * r['down_share']:.1f} % |"
        )
    return "\n".join(lines)


if __name__ == "__main__":  # python -m soclab.analysis.keypress [SEEDS] [--markdown]
    import sys

    n_seeds = int(next((a for a in sys.argv[1:] if a.isdigit()), "5"))
    rows = keypress_table(seeds=tuple(range(n_seeds)), noise=False)
    rows += keypress_table(seeds=tuple(range(n_seeds)), noise=True)
    print(markdown_table(rows) if "--markdown" in sys.argv else format_table(rows))
