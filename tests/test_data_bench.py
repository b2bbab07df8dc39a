"""The recorder benchmark runs and reports its figures (a benchmark, not a timed test)."""

from __future__ import annotations

import math

from soclab.data.bench import bench_recorder


def test_bench_recorder_reports_flat_figures(tmp_path):
    figures = bench_recorder(ticks=20, bulk_frames=5_000)
    assert figures["recorder_backend"] == "sqlite" and figures["recorder_ticks"] == 20
    for key in (
        "recorder_tick_mean_ms",
        "recorder_tick_p99_ms",
        "recorder_tick_max_ms",
        "recorder_bulk_frames_per_s",
        "recorder_raw_insert_frames_per_s",
    ):
        assert isinstance(figures[key], float) and math.isfinite(figures[key]) and figures[key] > 0
    assert (
        figures["recorder_tick_mean_ms"]
        <= figures["recorder_tick_p99_ms"]
        <= figures["recorder_tick_max_ms"]
    )
    assert all(isinstance(v, (int, float, str)) for v in figures.values())


def test_bench_only_rejects_an_unknown_name(capsys):
    from soclab.cli.main import main

    assert main(["bench", "--only", "engine,fitt"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'fitt'" in err[0] and "fit" in err[0]
