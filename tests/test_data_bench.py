"""The recorder benchmark runs and reports its figures (a benchmark, not a timed test)."""

from __future__ import annotations

import math

from data.bench import bench_recorder


def test_bench_recorder_reports_flat_figures(tmp_path):
    figures = bench_recorder(ticks=20, bulk_frames=5_000)
    assert figures["backend"] == "sqlite" and figures["ticks"] == 20
    for key in (
        "tick_mean_ms",
        "tick_p99_ms",
        "tick_max_ms",
        "bulk_frames_per_s",
        "raw_insert_frames_per_s",
    ):
        assert isinstance(figures[key], float) and math.isfinite(figures[key]) and figures[key] > 0
    assert figures["tick_mean_ms"] <= figures["tick_p99_ms"] <= figures["tick_max_ms"]
    assert all(isinstance(v, (int, float, str)) for v in figures.values())
