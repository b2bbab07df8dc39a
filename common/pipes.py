"""Output into a pipe that closes early (``soclab db runs | head -1``) ends quietly.

When the reader of a pipe exits, the next write raises ``BrokenPipeError``; Python
would print a traceback, and again at exit when it flushes ``stdout``. A command
stopped that way ends with :data:`BROKEN_PIPE_STATUS` and nothing on stderr, the way
a program killed by SIGPIPE ends in a shell. A participant session does not stop
for it: :func:`say` drops the terminal lines and the session goes on.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable

#: 128 + SIGPIPE, what a shell reports for a command ended by a closed pipe.
BROKEN_PIPE_STATUS = 128 + int(getattr(signal, "SIGPIPE", 13))


def silence_stdout() -> None:
    """Point ``stdout`` at the null device, so no later write or flush raises again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout is not a file (a test's buffer)
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives as long as the process


def quiet_on_broken_pipe(command: Callable[[], int]) -> int:
    """Run ``command``; a closed pipe on stdout ends it with status 141 and no traceback."""
    try:
        status = command()
        sys.stdout.flush()  # what is still buffered fails here, not at interpreter exit
        return status
    except BrokenPipeError:
        silence_stdout()
        return BROKEN_PIPE_STATUS


def say(line: str) -> None:
    """Print one line for the operator; a closed pipe silences the rest, nothing stops."""
    try:
        print(line, flush=True)
    except BrokenPipeError:
        silence_stdout()
