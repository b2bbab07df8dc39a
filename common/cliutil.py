"""Small helpers every subcommand shares, so options behave the same everywhere."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_db_argument(parser: argparse.ArgumentParser) -> None:
    """``--db URL`` on a subcommand, without hiding a ``--db`` given before it."""
    parser.add_argument(
        "--db",
        default=argparse.SUPPRESS,
        help="database URL (default: $SOCLAB_DB or sqlite:///data/soclab.sqlite)",
    )


def print_json(document: Any) -> None:
    """One JSON document on stdout, as every ``--json`` command promises."""
    json.dump(document, sys.stdout, indent=2, sort_keys=False, default=_plain)
    sys.stdout.write("\n")


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as plain JSON values."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def positive_int(what: str):
    """An argparse type: a whole number >= 1, with an error naming ``what``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{what} must be a whole number, got {text!r}"
            ) from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{what} must be >= 1, got {value}")
        return value

    return parse


def unit_interval(what: str):
    """An argparse type: a number in [0, 1] (K, CCL threshold), with an error naming ``what``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not 0.0 <= value <= 1.0:
            raise argparse.ArgumentTypeError(f"{what} must lie in [0, 1], got {text}")
        return value

    return parse
