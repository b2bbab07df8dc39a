"""Shared test setup: headless SDL, and paths to the shared reference data."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

# pygame must never try to open a real display or audio device in tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
# One BLAS/OpenMP thread per process: pytest-xdist already runs one worker per core,
# and OpenBLAS's spinning threads on the small matrices of the fits' L-BFGS-B steps
# (analysis/fit/ratings.py) make them several times slower on a busy machine.
# Set before numpy is first imported (here or in a subprocess a test starts).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parents[1]

# Byte-code caches even where PYTHONDONTWRITEBYTECODE is set: without them every worker
# compiles the test files' rewritten asserts again (about 4 s of CPU each) and every
# command a test starts compiles the package again. They go where numba's kernel cache
# already goes, the package's __pycache__ folders (ignored by git). Set before the test
# files are imported; the commands the tests start inherit it.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

SHARED = REPO.parent / "shared"
COMPAS_DIR = SHARED / "compas-levels"


@pytest.fixture
def compas_dir() -> Path:
    """The original project's level files; tests using them skip when absent."""
    if not COMPAS_DIR.is_dir():
        pytest.skip(f"COMPAS level files not found at {COMPAS_DIR}")
    return COMPAS_DIR


# --- data layer: a real PostgreSQL server and a fresh database per test -------------
# CI may start its own server and set SOCLAB_TEST_PG_URL to a superuser URL of it
# (e.g. postgresql://postgres@127.0.0.1:5432/postgres); otherwise a throw-away
# cluster is started from the local PostgreSQL binaries (see data/pgtest.py).
PG_URL_ENV = "SOCLAB_TEST_PG_URL"


@pytest.fixture(scope="session")
def pg_admin_url():
    """Superuser URL of a running PostgreSQL server (started here if needed)."""
    from soclab.data.pgtest import PgServer, find_pg_bin

    url = os.environ.get(PG_URL_ENV)
    if url:
        yield url
        return
    if find_pg_bin() is None:
        pytest.skip(
            f"no PostgreSQL server binaries (initdb, pg_ctl) found and {PG_URL_ENV} not set"
        )
    server = PgServer()
    server.start()
    try:
        yield server.admin_url
    finally:
        server.stop()


@pytest.fixture
def pg_url(pg_admin_url):
    """URL of a fresh, empty PostgreSQL database, dropped after the test."""
    from soclab.data import read
    from soclab.data.pgtest import create_database, drop_database

    url = create_database(pg_admin_url)
    yield url
    read.dispose()
    drop_database(pg_admin_url, url)


@pytest.fixture
def sqlite_url(tmp_path):
    """URL of a not yet existing SQLite file in a fresh directory."""
    from soclab.data import read

    yield f"sqlite:///{tmp_path / 'db' / 'soclab.sqlite'}"
    read.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request):
    """Run a data-layer test once on SQLite and once on a real PostgreSQL server."""
    name = "sqlite_url" if request.param == "sqlite" else "pg_url"
    return request.getfixturevalue(name)


@pytest.hookimpl(optionalhook=True)  # (a hook of pytest-xdist, absent under -p no:xdist)
def pytest_xdist_auto_num_workers(config):
    """``-n auto`` starts one worker more than there are cores.

    About a fifth of the suite's test time is spent waiting on the clock, not the CPU:
    paced sessions played in real time, a real window, signals sent mid-level. With one
    worker per core, a core idles while its worker waits; the extra worker fills it
    (on 2 cores, a fresh clone: 198-269 s over six runs with 3 workers, 312 s with 4,
    243-307 s over nine with 2). ``PYTEST_XDIST_AUTO_NUM_WORKERS`` still decides when set.
    """
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    return len(os.sched_getaffinity(0)) + 1 if hasattr(os, "sched_getaffinity") else None


def pytest_configure(config):
    """Under pytest-xdist's default scheduling, a worker is handed one test at a time.

    By default each worker gets a quarter of its share of the tests at once, in
    collection order, so the slow tests (first, see below) would all go to the first
    worker. One at a time, whichever worker is free takes the next test.
    """
    if getattr(config.option, "dist", "no") == "load" and config.option.maxschedchunk is None:
        config.option.maxschedchunk = 1


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist, the tests marked slow run first.

    The suite's wall time is that of its busiest worker: started first, the long tests
    spread over the workers while there is still a queue of short ones to even out
    their finish. Without workers the order stays the files' (for ``-x`` runs).
    """
    if hasattr(config, "workerinput"):
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)


#: the controller's process that loads (or compiles) the kernels
_WARM_PROC = pytest.StashKey()


def pytest_sessionstart(session):
    """Under pytest-xdist, the controller starts one process that loads the kernels
    before any test runs (tests/kernel_warm.py); on a fresh checkout it compiles them
    (about 18 s of CPU) and writes numba's cache while the workers collect the tests.

    The slow tests run first (above), and many start commands that step the engine or the
    model. On a fresh checkout each of those would compile the kernels again until some
    process had written the cache; compiled once first, every command a test starts finds
    them cached (about 0.5 s). One process compiles: three compiling at once cost 59 s of
    CPU against 29 s for one, CPU the other tests then lack. Nothing is compiled with
    ``SOCLAB_KERNELS=numpy``.
    """
    config = session.config
    if hasattr(config, "workerinput") or getattr(config.option, "dist", "no") == "no":
        return
    from soclab.common.kernels import use_compiled

    if not use_compiled():
        return
    import subprocess

    proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("kernel_warm.py"))],
        stdout=subprocess.PIPE,
        text=True,
    )
    proc.stdout.readline()  # "locked": the lock is held before any worker asks for it
    config.stash[_WARM_PROC] = proc


def pytest_collection_finish(session):
    """A worker, its tests collected, loads the kernels: it waits (a shared lock) while
    the controller's process compiles them, then loads numba's cache beside the others."""
    if not hasattr(session.config, "workerinput"):
        return
    from soclab.common.kernels import use_compiled

    if use_compiled():
        from tests.kernel_warm import warm_under_lock

        warm_under_lock(shared=True)


def pytest_sessionfinish(session):
    proc = session.config.stash.get(_WARM_PROC, None)
    if proc is not None:
        proc.wait()
        proc.stdout.close()
