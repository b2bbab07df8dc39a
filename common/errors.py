"""The one error type for bad input anywhere in soclab.

A level file, a command-line value or a database address that is wrong raises
``BadInput``. The command line turns it into one line on stderr and exit status 2,
so every layer reports bad input the same way and no traceback reaches a user.
"""

from __future__ import annotations


class BadInput(ValueError):
    """Input a user supplied is wrong; the message names the file/field/value."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message
