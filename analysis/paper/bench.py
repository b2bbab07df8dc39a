"""Paper-study speed (docs/design.md §9: 60 cells × 20 seeds in under 2 minutes on 2 cores).

:func:`bench_paper` runs the **full** study — ``soclab paper --seeds 20`` with every
step: grid on all cores, example runs, recording into a throw-away SQLite file,
statistics, figures and report into a temporary directory — and times it. No
extrapolation: the full grid takes seconds, so it is measured as a user runs it
(minus interpreter start-up). A benchmark, never a timed test.

The default study runs both noise settings (noise-free and default noise), so it
simulates twice the 60 × 20 runs of the target; the target is kept for the whole
default command, the stricter reading.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path


def bench_paper(n_seeds: int = 20, workers: int | None = None) -> dict:
    """Wall time of the whole paper study (target < 120 s on 2 cores)."""
    from soclab.analysis.paper.run import run_paper

    workers = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="soclab-paper-bench-") as tmp:
        db = f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        t0 = time.perf_counter()
        doc = run_paper(n_seeds, Path(tmp) / "out", workers=workers, db=db, progress=False)
        total = time.perf_counter() - t0
    t = doc["timings"]
    return {
        "paper_seeds": n_seeds,
        "paper_runs": doc["n_runs"],
        "paper_noise_settings": doc["noise"],
        "paper_workers": workers,
        "paper_method": "full run (no extrapolation)",
        "paper_grid_seconds": t["grid_s"],
        "paper_record_seconds": t.get("record_s"),
        "paper_figures_seconds": t["figures_s"],
        "paper_total_seconds": round(total, 2),
        "paper_target_seconds": 120,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_paper(), indent=2))
