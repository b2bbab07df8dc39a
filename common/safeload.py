"""Read an input file the safe way: a regular file of bounded size, parsed into one line.

Level files, study files, declarative memory and rescue files are read through
:func:`read_text` and :func:`load_toml` / :func:`load_json`, so a path that is a
FIFO (which would block the reader forever), a device such as ``/dev/zero`` (which
would fill the memory), a directory, a path too long for the system, a file larger
than :data:`MAX_INPUT_BYTES`, text that is not UTF-8, or a document nested so deeply
that the parser recurses out of stack all give one :class:`BadInput` line naming the
file, instead of a hang or a traceback (docs/design.md §8: exit status 2).
"""

from __future__ import annotations

import json
import os
import stat
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from soclab.common.errors import BadInput

#: No input file soclab reads by hand is larger than this (a level of the maximal
#: size is ~1 MB); a rescue file holds a whole session and gets its own cap.
MAX_INPUT_BYTES = 8 * 2**20
#: A rescue file holds every frame of a session (about 100 bytes per tick).
MAX_RESCUE_BYTES = 2 * 2**30

T = TypeVar("T")


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def exists(path: str | Path) -> bool:
    """``Path.exists`` that answers False instead of raising (too long a name, a bad byte)."""
    try:
        return Path(path).exists()
    except (OSError, ValueError):
        return False


def read_bytes(path: str | Path, what: str, max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; ``BadInput`` otherwise."""
    p = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; fstat then refuses it.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise BadInput(f"{p}: {what} not found") from None
    except (OSError, ValueError) as exc:
        text = _reason(exc) if isinstance(exc, OSError) else str(exc)
        raise BadInput(f"{_short(p)}: cannot read {what}: {text}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise BadInput(f"{p}: cannot read {what}: {_kind(st.st_mode)}, not a regular file")
        if st.st_size > max_bytes:
            raise BadInput(
                f"{p}: {what} is {st.st_size / 2**20:.1f} MB, larger than the "
                f"{max_bytes / 2**20:.0f} MB an input file may be"
            )
        chunks, total = [], 0
        while chunk := os.read(fd, 1 << 20):
            total += len(chunk)
            if total > max_bytes:  # the file grew while read
                raise BadInput(f"{p}: {what} is larger than {max_bytes / 2**20:.0f} MB")
            chunks.append(chunk)
        return b"".join(chunks)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read {what}: {_reason(exc)}") from None
    finally:
        os.close(fd)


def _short(p: Path, limit: int = 120) -> str:
    text = str(p)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_text(path: str | Path, what: str, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """A regular file's UTF-8 text (see :func:`read_bytes`)."""
    raw = read_bytes(path, what, max_bytes)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BadInput(f"{path}: cannot read {what}: not UTF-8 text ({exc.reason})") from None


def bounded(source: str, fn: Callable[[], T]) -> T:
    """Run a parse or validation step; deep nesting and exhausted memory become one line."""
    try:
        return fn()
    except RecursionError:
        raise BadInput(f"{source}: nested too deeply to be an input file") from None
    except MemoryError:
        raise BadInput(f"{source}: too large to read") from None


def load_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Read and parse a TOML file; every failure is a one-line ``BadInput``."""
    text = read_text(path, what)

    def parse() -> dict[str, Any]:
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise BadInput(f"{path}: TOML syntax error: {exc}") from None

    return bounded(str(path), parse)


def load_json(path: str | Path, what: str, max_bytes: int = MAX_INPUT_BYTES) -> Any:
    """Read and parse a JSON file; every failure is a one-line ``BadInput``."""
    raw = read_bytes(path, what, max_bytes)

    def parse() -> Any:
        try:
            return json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise BadInput(f"{path}: not JSON ({exc})") from None

    return bounded(str(path), parse)
