"""Analysis subcommands: each lives in its own ``*_cli`` module with ``add_parser``.

``paper`` (the simulation study), ``replay``, ``fit``, ``recover`` and ``report``
are registered here when their module exists, so a command that is not built yet
is simply absent from ``soclab --help``.
"""

from __future__ import annotations

import argparse
import importlib

SUBMODULES = (
    "soclab.analysis.paper_cli",
    "soclab.analysis.replay_cli",
    "soclab.analysis.fit_cli",
    "soclab.analysis.report_cli",
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    for name in SUBMODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.add_parser(sub)
