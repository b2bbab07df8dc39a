"""Several searches of the fit in lockstep, their objective calls evaluated as one batch.

The fit runs scipy's differential evolution from several starts (analysis/fit/optimise.py).
Run one after the other, each generation of each start is simulated as its own batch,
one task per level; and a simulation task costs mostly per tick, little per run, so
the number of batches, not of simulated runs, sets the time. Here each search runs in
its own thread, and a call of its objective does not evaluate anything: it hands its
points to the caller's thread, which waits until every search still running has asked,
evaluates all their points as one batch, and hands each search its values. The
objective is a deterministic function of the points (common random numbers, a cache of
evaluated points), so every search visits exactly what it would visit alone and returns
the same result; only the batching changes. The simulations run in the caller's thread,
where an interrupt (Ctrl-C) arrives; the search threads are daemons waiting on it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

#: A search: given its objective (points -> values), runs to its end and returns a result.
Search = Callable[[Callable[[np.ndarray], np.ndarray]], Any]


def run_in_lockstep(
    evaluate: Callable[[list[np.ndarray]], list[np.ndarray]], searches: Sequence[Search]
) -> list[Any]:
    """Run ``searches`` together; ``evaluate`` gets the pending points of every running
    search (in search order) and returns their values; returns each search's result.

    An exception in a search is raised here once every search has ended or waits.
    """
    n = len(searches)
    cv = threading.Condition()
    pending: dict[int, np.ndarray] = {}
    answers: dict[int, np.ndarray] = {}
    results: list[Any] = [None] * n
    errors: list[BaseException | None] = [None] * n
    finished = [False] * n

    def worker(i: int) -> None:
        def objective(x: np.ndarray) -> np.ndarray:
            with cv:
                pending[i] = x
                cv.notify_all()
                while i not in answers:
                    cv.wait()
                return answers.pop(i)

        try:
            results[i] = searches[i](objective)
        except BaseException as exc:  # handed to the caller's thread, raised there
            errors[i] = exc
        finally:
            with cv:
                finished[i] = True
                cv.notify_all()

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    while True:
        with cv:
            while not all(finished[i] or i in pending for i in range(n)):
                cv.wait()
            if all(finished) or any(e is not None for e in errors):
                break
            batch = dict(sorted(pending.items()))
            pending.clear()
        values = evaluate(list(batch.values()))
        with cv:
            answers.update(zip(batch, values, strict=True))
            cv.notify_all()
    for e in errors:
        if e is not None:
            raise e
    for t in threads:
        t.join()
    return results
