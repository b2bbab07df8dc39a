"""Progress bars for long commands: on a terminal only, never in ``--json`` output.

``recover``, ``fit``, ``bench`` and ``play`` show how far they are when a person
watches a terminal. When their output goes to a file, a pipe or a program (``--json``,
CI logs, ``| tee``), a bar's carriage returns would only garble it, so nothing extra
is written at all.
"""

from __future__ import annotations

import sys
from typing import Any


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
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(disable=not enabled, file=sys.stderr, **kwargs)
