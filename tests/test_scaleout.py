"""Local worker processes get one BLAS thread each, unless the user chose otherwise."""

from __future__ import annotations

import os

from soclab.analysis.scaleout import BLAS_THREAD_VARS, TaskRunner


def blas_threads(_: int) -> dict[str, str | None]:
    """What a worker process sees (module level, so a spawned worker can import it)."""
    return {name: os.environ.get(name) for name in BLAS_THREAD_VARS}


def test_workers_get_one_blas_thread_and_a_users_choice_is_kept(monkeypatch):
    for name in BLAS_THREAD_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")
    with TaskRunner(workers=2) as runner:
        seen = runner.map(blas_threads, [0, 1])
    assert (
        seen == [{"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "3"}] * 2
    )
