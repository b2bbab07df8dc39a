"""Progress bars for long commands: on a terminal only, never in ``--json`` output.

``recover``, ``fit``, ``bench`` and ``play`` show how far they are when a person
watches a terminal. When their output goes to a file, a pipe or a program (``--json``,
CI logs, ``| tee``), a bar's carriage returns would only garble it, so nothing extra
is written at all.

A bar is built with the termination signals deferred (:func:`soclab.common.signals.deferred`):
a SIGTERM that landed inside tqdm's constructor would leave a half-built bar whose
finaliser fails ("Exception ignored in tqdm.__del__") on the way out. The signal is
raised as soon as the bar is complete.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from soclab.common import signals


def wanted(json_output: bool = False) -> bool:
    """Whether to draw bars: not for ``--json``, and only when stdout and stderr are terminals."""
    if json_output:
        return False
    try:
        return bool(sys.stdout.isatty() and sys.stderr.isatty())
    except (AttributeError, ValueError):  # closed or replaced streams
        return False


def bar(enabled: bool, **kwargs: Any) -> Any:
    """A tqdm bar on stderr, or a disabled one (which writes nothing) when not ``enabled``."""
    from tqdm import tqdm

    kwargs.setdefault("leave", False)
    if enabled and not _columns():
        # A terminal that reports no width (serial console, bare pty): tqdm would draw
        # a bar of width 0, i.e. nothing.
        kwargs.setdefault("ncols", 80)
        kwargs.setdefault("nrows", 24)
    else:
        kwargs.setdefault("dynamic_ncols", True)
    with signals.deferred():
        return tqdm(disable=not enabled, file=sys.stderr, **kwargs)


def _columns() -> int:
    try:
        return os.get_terminal_size(sys.stderr.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0
