"""Run independent tasks serially, on local processes, or on Dask — with the same results.

``map_tasks(fn, tasks, scheduler=None, workers=None)`` is the one entry point the
fitting, recovery and (if it wants) the paper grid use::

    results = map_tasks(simulate_chunk, chunks)                      # serial
    results = map_tasks(simulate_chunk, chunks, workers=2)           # 2 local processes
    results = map_tasks(simulate_chunk, chunks, scheduler="local")   # a distributed.LocalCluster
    results = map_tasks(simulate_chunk, chunks, scheduler="tcp://10.0.0.5:8786")  # a cluster

``TaskRunner`` is the same as a context manager, so a fit that maps many rounds keeps
one pool or cluster alive. Results come back in task order whatever the backend.

Why results are identical across backends: a task is a pure function of its
arguments (every random draw comes from seeds inside the task, never from a global
RNG or from which worker runs it), and model agents are bit-identical whatever
batch they run in (docs/design.md §3), so how tasks are split over workers cannot change a
number. ``fn`` must be a module-level function (it is pickled).

**Stopping.** A signal (SIGINT, SIGTERM, SIGHUP; see ``common/signals.py``) ends the
local worker processes at once, so leaving the runner does not wait for their tasks
and no worker, queue or semaphore outlives the command; a local Dask cluster is left
to its own shutdown (its nannies end their workers), with its tasks cancelled. Local
workers ignore Ctrl-C themselves: the parent ends them.

**Progress.** With ``progress="label"`` (or inside :func:`show_progress`), one tqdm
bar counts the tasks done against the tasks submitted so far, over all maps of the
runner; see ``common/progress.py`` for when bars are drawn at all.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import contextvars
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from soclab.common import progress as progress_bars
from soclab.common import signals
from soclab.common.errors import BadInput

LOCAL_CLUSTER = ("local", "dask", "localcluster")

#: The progress label of runners created without one (set by :func:`show_progress`).
_PROGRESS: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "soclab_progress", default=None
)


@contextlib.contextmanager
def show_progress(label: str | None) -> Iterator[None]:
    """Runners created in the block draw a task bar labelled ``label`` (``None``: no bar).

    For commands whose runner is made deep inside a library call (``fit``), so the
    command line decides about bars without threading a flag through every layer.
    """
    token = _PROGRESS.set(label)
    try:
        yield
    finally:
        _PROGRESS.reset(token)


def default_workers() -> int:
    """Worker count when none is given: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _quiet_dask() -> None:
    """On a signal: Dask's shutdown chatter (interrupted gathers, workers ended after
    their grace period) says nothing that the command's one-line stop does not."""
    import logging

    for name in ("distributed", "asyncio", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


#: The thread-count variables of the BLAS and OpenMP libraries numpy and scipy may load.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread_in_workers() -> None:
    """Give the worker processes started from now on one BLAS thread each.

    Each worker already takes a core; a BLAS library that also starts one thread per
    core in every worker oversubscribes them, and the fits' small matrix steps then
    run several times slower. The variables are read when a process loads its BLAS,
    so setting them here reaches the workers (spawned later) and not this process,
    whose library is loaded already. A value the user set is left as it is.
    """
    for name in BLAS_THREAD_VARS:
        os.environ.setdefault(name, "1")


class TaskRunner:
    """Maps a function over tasks on one backend; use as a context manager.

    ``scheduler``: ``None`` → local processes (``workers`` > 1) or serial;
    ``"local"`` → a new ``distributed.LocalCluster`` with ``workers`` single-threaded
    worker processes; any other string → the address of a running Dask scheduler.
    """

    def __init__(
        self,
        scheduler: str | None = None,
        workers: int | None = None,
        progress: str | None = None,
    ) -> None:
        if workers is not None and workers < 1:
            raise BadInput(f"--workers {workers}: must be >= 1")
        self.scheduler = scheduler
        self.workers = workers
        self.backend = "serial"
        self.progress = progress if progress is not None else _PROGRESS.get()
        self._pool: cf.ProcessPoolExecutor | None = None
        self._client: Any = None
        self._cluster: Any = None
        self._bar: Any = None
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> TaskRunner:
        if self.scheduler is not None:
            try:
                from distributed import Client, LocalCluster
            except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
                raise BadInput(
                    f"--dask/--scheduler: dask.distributed is not installed ({exc})"
                ) from None
            if self.scheduler.lower() in LOCAL_CLUSTER:
                one_blas_thread_in_workers()
                self._cluster = LocalCluster(
                    n_workers=self.workers or min(2, default_workers()),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                )
                self._client = Client(self._cluster)
                self.backend = "dask-localcluster"
            else:
                try:
                    self._client = Client(self.scheduler, timeout=10)
                except OSError as exc:
                    raise BadInput(f"--scheduler {self.scheduler}: cannot connect: {exc}") from None
                self.backend = f"dask-scheduler {self.scheduler}"
            self._stack.enter_context(signals.on_signal(_quiet_dask))
            self._stack.enter_context(signals.children_managed())  # the nannies end them
        elif self.workers is not None and self.workers > 1:
            one_blas_thread_in_workers()
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=mp.get_context("spawn"),
                initializer=signals.ignore_in_worker,
            )
            self.backend = f"processes x{self.workers}"
        if self.progress:
            self._bar = progress_bars.bar(True, total=0, desc=self.progress, unit="task")
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._stack.close()
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> list[Any]:
        """``[fn(t) for t in tasks]``, run on this runner's backend, in task order."""
        tasks = list(tasks)
        if not tasks:
            return []
        bar = self._bar
        if bar is not None:
            bar.total += len(tasks)
            bar.refresh()
        if self._client is not None:
            futures = self._client.map(fn, tasks, pure=False)
            try:
                if bar is not None:
                    from distributed import as_completed

                    for _ in as_completed(futures):
                        bar.update()
                return self._client.gather(futures)
            except BaseException:
                # Stopped (a signal, a failed task): nothing should keep the cluster busy.
                with contextlib.suppress(Exception):
                    self._client.cancel(futures)
                raise
        results = (
            self._pool.map(fn, tasks)
            if self._pool is not None and len(tasks) > 1
            else (fn(t) for t in tasks)
        )
        out = []
        for result in results:
            out.append(result)
            if bar is not None:
                bar.update()
        return out


def map_tasks(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    scheduler: str | None = None,
    workers: int | None = None,
) -> list[Any]:
    """One-shot :class:`TaskRunner` map (see the module docstring)."""
    with TaskRunner(scheduler, workers) as runner:
        return runner.map(fn, tasks)
