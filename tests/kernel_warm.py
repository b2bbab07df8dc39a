"""Load the compiled kernels once per test process, compiling them once per checkout.

On a fresh checkout the kernels compile in about 18 s of CPU and numba writes its cache
beside their source; afterwards a process loads them in about 1.5 s. Under pytest-xdist
the controller starts this file as a process of its own (``python tests/kernel_warm.py``)
that holds the lock exclusively while it compiles or loads, and the workers, once they
have collected the tests, take the lock shared: they wait for that one compile, then load
the cache side by side. Without workers the session warms itself under the exclusive lock.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

try:
    import fcntl
except ImportError:  # (not POSIX: no lock, each process compiles for itself)
    fcntl = None


def lock_path() -> Path:
    """The lock file of this checkout (the kernels' cache is the checkout's)."""
    tag = hashlib.sha256(str(REPO).encode()).hexdigest()[:12]
    return Path(tempfile.gettempdir()) / f"soclab-kernels-{tag}.lock"


def warm() -> None:
    """Step the engine and the model once with every kernel signature the suite uses:
    a lone agent with the dynamic K (eq. 2-4) and a mixed batch."""
    from soclab.levels.registry import load_level
    from soclab.model.params import ModelParams
    from soclab.model.simulation import simulate

    level = load_level("c")
    simulate(level, ModelParams.full(k=None), [0], record_internals=True, record_frames=True)
    simulate(level, [ModelParams.full(k=0.5), ModelParams.baseline()], [1, 2], record_frames=True)


def warm_under_lock(shared: bool, announce: bool = False) -> None:
    """:func:`warm` while holding this checkout's lock, shared or exclusive; with
    ``announce``, say on stdout once the lock is held (the controller waits for that
    line, so that no worker takes the lock first)."""
    with lock_path().open("a") as fh:
        if fcntl is not None:
            fcntl.flock(fh, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        if announce:
            print("locked", flush=True)
        try:
            warm()
        finally:
            if fcntl is not None:
                fcntl.flock(fh, fcntl.LOCK_UN)


if __name__ == "__main__":
    warm_under_lock(shared=False, announce=True)
