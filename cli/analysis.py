"""Analysis subcommands: ``paper`` (the simulation study), ``replay``, ``fit`` with
``recover``, and ``report``, each from its own module's ``add_parser``.
"""

from __future__ import annotations

import argparse

from soclab.cli import fit, paper, recover, replay, report


def add_parser(sub: argparse._SubParsersAction) -> None:
    for module in (paper, replay, fit, recover, report):
        module.add_parser(sub)
