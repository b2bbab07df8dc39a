"""One way for every command to stop on SIGINT, SIGTERM and SIGHUP.

A shutdown, ``timeout``, an experimenter's ``kill`` or a closed terminal must end a
command the way Ctrl-C does: the exception unwinds the stack, so every ``finally``
and ``with`` block runs (the recorder flushes and marks the run and session
``aborted``, worker pools and clusters close), then the command line prints one line
and exits with 128 + the signal's number, as a shell reports a process killed by it.

:func:`handling_signals` installs the handler. The handler records the signal (a
flag) and, outside a :func:`deferred` block, delivers it: it raises
:class:`Terminated` (a ``KeyboardInterrupt``, so code that already cleans up after
Ctrl-C cleans up after a SIGTERM too) in the main thread. Inside a :func:`deferred`
block (creating the schema, a write transaction) it only sets the flag; the block's
end is the safe point that raises. Long loops call :func:`checkpoint` (the app's
tick loop, waits on the database writer) to raise a pending signal there.

A raise can still be swallowed when the signal lands inside a weakref callback or a
finaliser (Python prints "Exception ignored" and goes on). A hook on
``sys.unraisablehook`` notices that and delivers the signal again a moment later, so
a signal is never lost. A **second** signal after the first was delivered (or while
it waits at a deferred block) always stops the process at once: one line, exit
status 128 + signal, whatever the cleanup was doing.

Before raising, the registered *cleanups* (:func:`on_signal`), which must be quick,
run, and then every live ``multiprocessing`` child is terminated
(:func:`terminate_children`): a pool's ``with`` block then finds its workers gone
and closes at once instead of waiting for minutes of running tasks, whichever module
made the pool. Children that their owner must end itself (a Dask cluster's nannies
would restart killed workers) are kept out of that with :func:`children_managed`.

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
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

#: The signals that end a command cleanly (SIGKILL cannot be caught).
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_cleanups: list[Callable[[], None]] = []
_received: list[int] = []
_installed = False
_managed = [0]  # > 0 while some owner ends its own children (see children_managed)
_owner = [0]  # the process that installed the handler (a forked worker inherits it)
_delivered = [False]  # Terminated was raised for the signal in _received
_deferring = [0]  # > 0 inside deferred(): the signal waits for the block's end
_again = [False]  # the next signal is our own re-delivery of a swallowed one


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
    if _again[0] and _received and signum == _received[0]:
        _again[0] = False  # our own re-delivery (see _unraisable), not a second signal
    elif _received and (_delivered[0] or _deferring[0]):
        _force_exit(signum)
    if not _received:
        _received.append(signum)
    if _deferring[0]:
        return  # raised where the deferred block ends
    _deliver()


def _deliver() -> None:
    signum = _received[0]
    _delivered[0] = True
    for fn in list(reversed(_cleanups)):
        with contextlib.suppress(Exception):
            fn()
    if not _managed[0]:
        terminate_children()
    raise Terminated(signum)


def _force_exit(signum: int) -> None:
    """A second signal: stop now, whatever the cleanup of the first was doing."""
    with contextlib.suppress(Exception):
        if not _managed[0]:
            terminate_children()
        name = signal.Signals(signum).name
        sys.stderr.write(f"soclab: stopped by a second {name}; cleanup cut short\n")
        sys.stderr.flush()
    os._exit(128 + signum)


def checkpoint() -> None:
    """A safe point: raise :class:`Terminated` if a signal arrived and was not raised yet."""
    if _received and not _delivered[0] and not _deferring[0] and _installed:
        if threading.current_thread() is threading.main_thread():
            _deliver()


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block a signal must not interrupt (schema creation, a write); raised at its end."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _deferring[0] += 1
    try:
        yield
    finally:
        _deferring[0] -= 1
        checkpoint()  # the signal, if one came, is why the command stops: it goes first


def _unraisable(hook: Callable[[Any], None]) -> Callable[[Any], None]:
    """Wrap ``sys.unraisablehook``: a swallowed :class:`Terminated` is delivered again."""

    def wrapped(unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, Terminated) and _installed:
            _delivered[0] = False
            _again[0] = True
            signum = unraisable.exc_value.signum
            # From a thread, a moment later: the main thread is then back in plain code.
            threading.Timer(0.02, os.kill, (os.getpid(), signum)).start()
            return
        hook(unraisable)

    wrapped.soclab = True  # type: ignore[attr-defined]
    return wrapped


def install() -> None:
    """Install the handler for :data:`SIGNALS` (main thread only; a no-op elsewhere)."""
    global _installed
    if threading.current_thread() is not threading.main_thread():
        return
    _owner[0] = os.getpid()
    for sig in SIGNALS:
        signal.signal(sig, _handler)
    if not getattr(sys.unraisablehook, "soclab", False):
        sys.unraisablehook = _unraisable(sys.unraisablehook)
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
    hook = sys.unraisablehook
    was_installed = _installed
    _received.clear()
    _delivered[0] = _again[0] = False
    install()
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        sys.unraisablehook = hook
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
