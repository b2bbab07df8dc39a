"""``soclab ARGV`` run in the test's own process, for tests about what a command says.

A fresh interpreter costs a second or two (python start and soclab's imports) per call;
tests whose point is a real process (signals, exit of a killed station, the installed
entry point) keep ``subprocess``. This runs :func:`soclab.cli.main.main` and returns
what ``subprocess.run(..., capture_output=True, text=True)`` would: the exit status
(argparse's own exits included) and the text written to stdout and stderr.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess


def soclab_here(
    *args: str, cwd: str | os.PathLike[str] | None = None
) -> subprocess.CompletedProcess[str]:
    """Run ``soclab ARGS`` in this process (from ``cwd`` if given, as a command started
    there would); an exception other than an exit propagates."""
    from soclab.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        with contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext():
            try:
                code = main(list(args))
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return subprocess.CompletedProcess(["soclab", *args], code, out.getvalue(), err.getvalue())
