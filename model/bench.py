"""Model speed (design §9): one agent vs real time, and 1000 agents in level-runs/s.

Both figures run the engine and the full model together through
:func:`model.simulation.simulate` on a paper level of about 25 s, exactly as a study
would, without recording internals. Benchmarks, not timed tests.
"""

from __future__ import annotations

import time

from soclab.common.clock import DT


def bench_model(
    level_id: str = "a_cone_marked_light",
    n_agents: int = 1000,
    repeats: int = 3,
    single_repeats: int = 7,
) -> dict:
    """Single-agent real-time multiple (target >= 100) and batched level-runs/s (target >= 200).

    The model runs with its default sensorimotor noise. Each figure is the best of
    several runs (a single run takes ~0.2 s, so it is easily hit by other load).
    """
    from soclab.levels.registry import load_level
    from soclab.model.params import ModelParams
    from soclab.model.simulation import simulate

    level = load_level(level_id)
    params = ModelParams.full(k=0.5, threshold=0.5)
    simulate(level, params, [0], max_ticks=60)  # warm-up (imports, caches)
    best_single = float("inf")
    ticks = 0
    for r in range(single_repeats):
        t0 = time.perf_counter()
        res = simulate(level, params, [r])
        best_single = min(best_single, time.perf_counter() - t0)
        ticks = int(res.ticks[0])
    level_s = ticks * DT
    best_batch = float("inf")
    for r in range(max(1, repeats - 1)):
        seeds = list(range(r * n_agents, (r + 1) * n_agents))
        t0 = time.perf_counter()
        res = simulate(level, params, seeds)
        best_batch = min(best_batch, time.perf_counter() - t0)
    runs_per_s = n_agents / best_batch
    return {
        "model_level": level_id,
        "model_level_seconds": round(level_s, 2),
        "model_single_seconds": round(best_single, 4),
        "model_single_realtime_x": round(level_s / best_single, 1),
        "model_single_target_x": 100,
        "model_batch": n_agents,
        "model_batch_seconds": round(best_batch, 3),
        "model_batch_level_runs_per_s": round(runs_per_s, 1),
        "model_batch_target_runs_per_s": 200,
        "model_batch_agent_ticks_per_s": round(n_agents * ticks / best_batch),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_model(), indent=2))
