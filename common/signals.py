"""One way for every command to stop on SIGINT, SIGTERM and SIGHUP.

A shutdown, ``timeout``, an experimenter's ``kill`` or a closed terminal must end a
command the way Ctrl-C does: the exception unwinds the stack, so every ``finally``
and ``with`` block runs (the recorder flushes and marks the run and session
``aborted``, worker pools and clusters close), then the command line prints one line
and exits with 128 + the signal's number, as a shell reports a process killed by it.

:func:`handling_signals` installs the handler. It raises :class:`Terminated` (a
``KeyboardInterrupt``, so code that already cleans up after Ctrl-C cleans up after a
SIGTERM too) in the main thread. Before raising, it runs the registered
*cleanups* (:func:`on_signal`), which must be quick, and then terminates every live
``multiprocessing`` child (:func:`terminate_children`): a pool's ``with`` block then
finds its workers gone and closes at once instead of waiting for minutes of running
tasks, whichever module made the pool. Children that their owner must end itself
(a Dask cluster's nannies would restart killed workers) are kept out of that with
:func:`children_managed`.

SDL (pygame's window layer) installs its own SIGINT/SIGTERM handlers when the
display opens unless a handler is already set, and turns the signal into a window
close, which the app answers with a "Quit?" dialog. The app therefore opens its
window with SDL's ``SDL_NO_SIGNAL_HANDLERS`` hint and calls :func:`reassert` after
opening it, so a signal is always a signal and a close button is always a person.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType

#: The signals that end a command cleanly (SIGKILL cannot be caught).
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_cleanups: list[Callable[[], None]] = []
_received: list[int] = []
_installed = False
_managed = [0]  # > 0 while some owner ends its own children (see children_managed)
_owner = [0]  # the process that installed the handler (a forked worker inherits it)


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by a signal; unwinds like Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)
        #: The one line the command line prints; code that knows more (what was kept,
        #: where) replaces it on the way out.
        self.message = f"stopped by {self.name}"

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_status(self) -> int:
        """128 + the signal's number, what a shell reports for a process it ended."""
        return 128 + self.signum


def received() -> int | None:
    """The first signal this process received since the handler was installed, if any."""
    return _received[0] if _received else None


def _handler(signum: int, frame: FrameType | None) -> None:
    if os.getpid() != _owner[0]:
        # A forked pool worker inherited the handler: it must simply die by the signal
        # (its parent stops the command), not unwind into its pool's result queue.
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    if _received:
        # Already stopping: a second signal must not interrupt the cleanup it started.
        return
    _received.append(signum)
    for fn in list(reversed(_cleanups)):
        with contextlib.suppress(Exception):
            fn()
    if not _managed[0]:
        terminate_children()
    raise Terminated(signum)


def install() -> None:
    """Install the handler for :data:`SIGNALS` (main thread only; a no-op elsewhere)."""
    global _installed
    if threading.current_thread() is not threading.main_thread():
        return
    _owner[0] = os.getpid()
    for sig in SIGNALS:
        signal.signal(sig, _handler)
    _installed = True


def reassert() -> None:
    """Put the handler back where a library (SDL) replaced it; call after opening a window."""
    if not _installed or threading.current_thread() is not threading.main_thread():
        return
    for sig in SIGNALS:
        if signal.getsignal(sig) is not _handler:
            signal.signal(sig, _handler)


@contextlib.contextmanager
def handling_signals() -> Iterator[None]:
    """Within the block, SIGINT/SIGTERM/SIGHUP raise :class:`Terminated`; restored after."""
    global _installed
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
    was_installed = _installed
    _received.clear()
    install()
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        _installed = was_installed


@contextlib.contextmanager
def on_signal(cleanup: Callable[[], None]) -> Iterator[None]:
    """Run ``cleanup`` (quick, non-blocking) when a signal arrives inside the block."""
    _cleanups.append(cleanup)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            _cleanups.remove(cleanup)


@contextlib.contextmanager
def children_managed() -> Iterator[None]:
    """Within the block a signal leaves ``multiprocessing`` children to their owner."""
    _managed[0] += 1
    try:
        yield
    finally:
        _managed[0] -= 1


def terminate_children() -> None:
    """SIGTERM every live ``multiprocessing`` child of this process (pool workers).

    A pool's ``shutdown`` then finds its workers gone and returns at once instead of
    waiting for their tasks; its queues and semaphores are released as the pool
    closes, so the resource tracker has nothing left to warn about.
    """
    for child in mp.active_children():
        with contextlib.suppress(Exception):
            child.terminate()


def ignore_in_worker() -> None:
    """Pool-worker initializer: Ctrl-C at a terminal goes to the whole process group;
    the parent handles it and ends the workers, so they need not print tracebacks."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
