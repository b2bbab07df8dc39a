"""What a command wrote to stderr besides the line naming its database."""

from __future__ import annotations

START = "soclab: database: "


def problem_text(err: str) -> str:
    """``err`` without the database start lines (each command prints them first)."""
    lines = err.splitlines(keepends=True)
    while lines and lines[0].startswith(START):
        lines.pop(0)
    assert not any(line.startswith(START) for line in lines), err
    return "".join(lines)
