"""Small helpers every subcommand shares, so options behave the same everywhere.

The argparse *types* below are the one place where a command-line value is
checked: a whole number, a finite real number in a range, a seed,
or an output location that can be written. argparse applies them while it parses,
so a bad value stops the command with one line and exit status 2 before any work
starts (see ``cli/main.py``). Each type rejects NaN, infinities, numbers
too large to mean anything, and text that is not a number; each message names the
value it got (argparse prefixes the option).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from soclab.common import typos

#: The largest seed: seeds are stored in signed 64-bit database columns.
MAX_SEED = 2**63 - 1
#: Largest id of a database row (signed 64-bit).
MAX_ROW_ID = 2**63 - 1


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2.

    A misspelt option is named as such, with the nearest real one
    (:mod:`common.typos`), by the parser of the subcommand it was given to.
    """

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        self._argv = list(sys.argv[1:] if args is None else args)
        parsed, extras = super().parse_known_args(args, namespace)
        if (unknown := typos.unknown_option(self, extras)) is not None:
            self.error(typos.message(self, unknown))
        return parsed, extras

    def error(self, message: str) -> None:  # type: ignore[override]
        # A misspelt option is the cause of whatever else went wrong ("X is required").
        unknown = typos.unknown_option(self, getattr(self, "_argv", []))
        if unknown is not None and not message.startswith("unknown option"):
            message = typos.message(self, unknown)
        message = typos.choice_hint(message)
        # A type's message names its option ("--seeds must be ..."), so anywhere the
        # value is checked it reads the same; argparse names it too: say it once.
        head, sep, rest = message.partition(": ")
        if sep and head.startswith("argument ") and rest.startswith(head[9:] + " "):
            message = rest
        message = " ".join(message.split())  # one line, whatever the value held
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def add_db_argument(parser: argparse.ArgumentParser) -> None:
    """``--db URL`` on a subcommand, without hiding a ``--db`` given before it."""
    parser.add_argument(
        "--db",
        default=argparse.SUPPRESS,
        help="database URL (default: $SOCLAB_DB, else the project file soclab.toml found "
        "upward, else data/soclab.sqlite here; simulations: their own database)",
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


def _shown(text: str) -> str:
    """A value as it may appear in a one-line message: quoted, escaped, at most 60 chars."""
    r = repr(text)
    return r if len(r) <= 60 else r[:57] + "..."


# ------------------------------------------------------------------ whole numbers
def whole_number(what: str, minimum: int | None = None, maximum: int | None = None):
    """An argparse type: a whole number in [minimum, maximum], with errors naming ``what``.

    Accepts decimal digits with an optional sign only (no ``1e3``, no ``0x10``), so
    nothing a user typed is silently reinterpreted.
    """

    def parse(text: str) -> int:
        stripped = text.strip()
        body = stripped[1:] if stripped[:1] in "+-" else stripped
        if not (body.isascii() and body.isdigit()) or len(body) > 30:
            raise argparse.ArgumentTypeError(
                f"{what} must be a whole number{_range(minimum, maximum)}, got {_shown(text)}"
            )
        value = int(stripped)
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(
                f"{what} must be a whole number{_range(minimum, maximum)}, got {value}"
            )
        return value

    return parse


def _range(lo: float | None, hi: float | None, lo_open: bool = False) -> str:
    """`` in [lo, hi]``, `` >= lo`` or `` <= hi``, for a message."""

    def num(v: float) -> str:
        return str(v) if isinstance(v, int) else f"{v:g}"

    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if lo_open else '>='} {num(lo)}"
    if lo is None:
        return f" <= {num(hi)}"
    return f" in {'(' if lo_open else '['}{num(lo)}, {num(hi)}]"


def positive_int(what: str, maximum: int | None = None):
    """An argparse type: a whole number >= 1 (and <= ``maximum``), with an error naming ``what``."""
    return whole_number(what, 1, maximum)


def seed_int(what: str):
    """An argparse type: a seed, a whole number in [0, 2**63 - 1] (numpy SeedSequence, the database)."""
    parse = whole_number(what, 0, MAX_SEED)

    def seed(text: str) -> int:
        try:
            return parse(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(
                f"{what} must be a whole number in [0, 2**63 - 1], got {_shown(text)}"
            ) from None

    return seed


# ------------------------------------------------------------------ real numbers
def _finite(what: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{what} must be a finite number, got {_shown(text)}"
        ) from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{what} must be a finite number, got {_shown(text)}")
    return value


def real_number(
    what: str,
    minimum: float | None = None,
    maximum: float | None = None,
    *,
    above_minimum: bool = False,
):
    """An argparse type: a finite number in [minimum, maximum] ((minimum, maximum] with
    ``above_minimum``); NaN and infinities are refused."""

    def parse(text: str) -> float:
        value = _finite(what, text)
        low = minimum is not None and (value <= minimum if above_minimum else value < minimum)
        if low or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(
                f"{what} must be a number{_range(minimum, maximum, above_minimum)}, "
                f"got {_shown(text)}"
            )
        return value

    return parse


def unit_interval(what: str):
    """An argparse type: a number in [0, 1] (K, CCL threshold), with an error naming ``what``."""
    return real_number(what, 0.0, 1.0)


# ------------------------------------------------------------------ output locations
def unwritable_reason(path: Path, *, directory: bool) -> str | None:
    """Why ``path`` cannot be written (as a directory, or as a file), or None if it can.

    Nothing is created: the nearest existing ancestor must be a directory in which a
    temporary file can be made (a real probe, since ``os.access`` says yes to root
    even on a read-only file system).
    """
    p = path  # as the commands use it: the shell, not soclab, expands '~'
    if p.exists():
        if directory and not p.is_dir():
            return "exists and is not a directory"
        if not directory and p.is_dir():
            return "is a directory"
    probe_in = p if (directory and p.is_dir()) else p.parent
    while not probe_in.exists():
        if probe_in == probe_in.parent:
            break
        probe_in = probe_in.parent
    if not probe_in.is_dir():
        return f"{probe_in} is not a directory"
    try:
        fd, name = tempfile.mkstemp(prefix=".soclab-write-check-", dir=probe_in)
    except OSError as exc:
        return f"cannot create a file in {probe_in} ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(name)
    return None


def _output(what: str, directory: bool) -> Callable[[str], str]:
    def parse(text: str) -> str:
        if not text or "\0" in text:
            raise argparse.ArgumentTypeError(f"{what} needs a path, got {_shown(text)}")
        try:
            reason = unwritable_reason(Path(text), directory=directory)
        except (OSError, ValueError, RuntimeError) as exc:  # e.g. a name too long
            reason = str(exc)
        if reason:
            raise argparse.ArgumentTypeError(f"{what} {_shown(text)}: {reason}")
        return text

    return parse


def output_dir(what: str) -> Callable[[str], str]:
    """An argparse type: a directory that exists or can be created, and can be written.

    Checked before any work starts, so a long computation never fails at its end
    for want of a place to put its results. Nothing is created here.
    """
    return _output(what, directory=True)


def output_file(what: str) -> Callable[[str], str]:
    """An argparse type: a file that can be written (its folder exists or can be created)."""
    return _output(what, directory=False)


def output_file_or_dir(what: str) -> Callable[[str], str]:
    """An argparse type: an existing directory, or else a file that can be written."""
    as_dir, as_file = output_dir(what), output_file(what)

    def parse(text: str) -> str:
        try:
            is_dir = bool(text) and Path(text).is_dir()
        except (OSError, ValueError):  # a name too long: as_file says so
            is_dir = False
        return as_dir(text) if is_dir else as_file(text)

    return parse


# ------------------------------------------------------------------ model parameters
#: Spellings of the model's parameters that commands refuse, and the spelling to use instead.
RENAMED_MODEL_OPTIONS = {"--params": "--k K --threshold T", "--model": "--k K --threshold T"}


def renamed_value(option: str, use: str) -> Callable[[str], Any]:
    """An argparse type that takes no value: ``option VALUE`` is one line naming ``use``."""

    def parse(text: str) -> Any:
        raise argparse.ArgumentTypeError(f"{option} {_shown(text)}: use {use}")

    return parse


def add_model_options(
    parser: argparse.ArgumentParser,
    *,
    baseline: bool = True,
    renamed: tuple[str, ...] = ("--params",),
    applies: str = "",
) -> None:
    """The model's parameters on a command, spelt the same everywhere.

    ``--k K`` (Kalman gain) and ``--threshold T`` (CCL threshold), each in [0, 1] and
    0.5 when not given, and with ``baseline`` ``--baseline`` (SCL only, dynamic K).
    A spelling in ``renamed`` stops the command with one line that names the new one
    (``--params 0.5,0.3: use --k K --threshold T``). ``applies``: when the options
    apply, for the help text (e.g. "with --agent model").
    """
    when = f" {applies}" if applies else ""
    group = parser.add_argument_group("model parameters")
    group.add_argument(
        "--k",
        type=unit_interval("--k"),
        default=None,
        metavar="K",
        help=f"Kalman gain K of the full model in [0, 1]{when} (default 0.5)",
    )
    group.add_argument(
        "--threshold",
        type=unit_interval("--threshold"),
        default=None,
        metavar="T",
        help=f"CCL threshold T of the full model in [0, 1]{when} (default 0.5)",
    )
    if baseline:
        group.add_argument(
            "--baseline",
            action="store_true",
            help=f"the baseline model{when}: SCL only, dynamic K, no CCL",
        )
    for option in renamed:
        group.add_argument(
            option,
            dest=f"renamed_{option.lstrip('-')}",
            type=renamed_value(option, RENAMED_MODEL_OPTIONS[option]),
            default=None,
            help=argparse.SUPPRESS,
        )


def model_options_given(args: argparse.Namespace) -> bool:
    """Whether any of the model's parameters was given on the command line."""
    return (
        getattr(args, "k", None) is not None
        or getattr(args, "threshold", None) is not None
        or bool(getattr(args, "baseline", False))
    )
