"""A misspelt option named as such, with the nearest real one (every ``soclab`` parser).

argparse checks required options before it looks at unknown ones, so
``soclab play --participnt P1`` would say "--participant is required", and an
unknown option of a subcommand would be reported by the top-level parser without the
subcommand's options to compare against. :func:`unknown_option` finds the first
token a parser does not know; :func:`message` says so and suggests the nearest
option of that parser. ``common.cliutil.OneLineParser`` calls both, so every
subcommand behaves the same.
"""

from __future__ import annotations

import argparse
import difflib
import re
from collections.abc import Sequence

#: What argparse reads as a negative number, i.e. a value and not an option.
_NEGATIVE_NUMBER = re.compile(r"^-\d+$|^-\d*\.\d+$")


def _option_strings(parser: argparse.ArgumentParser) -> list[str]:
    return [s for action in parser._actions for s in action.option_strings]


def _has_subcommands(parser: argparse.ArgumentParser) -> bool:
    return any(isinstance(a, argparse._SubParsersAction) for a in parser._actions)


def _action(token: str, parser: argparse.ArgumentParser) -> argparse.Action | None:
    """The action ``token`` names (exactly, by a unique prefix, or ``-n5``), or None."""
    name = token.split("=", 1)[0]
    table = parser._option_string_actions
    if name in table:
        return table[name]
    if not name.startswith("--"):
        return table.get(name[:2])
    if parser.allow_abbrev:
        found = {table[o] for o in table if o.startswith("--") and o.startswith(name)}
        if found:  # ambiguous prefixes argparse reports itself
            return next(iter(found))
    return None


def unknown_option(parser: argparse.ArgumentParser, argv: Sequence[str]) -> str | None:
    """The first option in ``argv`` that ``parser`` does not define, or None.

    Only the parser's own part of ``argv`` is looked at: up to its subcommand's name
    (what follows is the subcommand's), and never after ``--``.
    """
    stop_at_positional = _has_subcommands(parser)
    tokens = iter(argv)
    for token in tokens:
        if token == "--":
            return None
        if len(token) < 2 or not token.startswith("-") or _NEGATIVE_NUMBER.match(token):
            if stop_at_positional:
                return None
            continue
        action = _action(token, parser)
        if action is None:
            return token.split("=", 1)[0]
        if action.nargs != 0 and "=" not in token and (token[1] == "-" or len(token) == 2):
            next(tokens, None)  # the option's value, whatever it looks like
    return None


def message(parser: argparse.ArgumentParser, option: str) -> str:
    """``unknown option --x; did you mean --y?`` (or where to look when nothing is near)."""
    longs = [o for o in _option_strings(parser) if o.startswith("--") and o != "--help"]
    near = difflib.get_close_matches(option, longs, n=1, cutoff=0.6)
    if near:
        return f"unknown option {option}; did you mean {near[0]}?"
    return f"unknown option {option} (see {parser.prog} --help)"


def choice_hint(message: str) -> str:
    """argparse's "invalid choice: 'plya' (choose from ...)" with the nearest choice named."""
    found = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
    if not found:
        return message
    choices = re.findall(r"'([^']*)'", found.group(2)) or [
        c.strip() for c in found.group(2).split(",")
    ]
    near = difflib.get_close_matches(found.group(1), choices, n=1, cutoff=0.6)
    return f"{message}; did you mean {near[0]!r}?" if near else message
