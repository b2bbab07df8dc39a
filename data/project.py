"""The study's project file, ``soclab.toml``: where its databases are, whatever the directory.

A command looks for ``soclab.toml`` in the working directory and then in each parent
directory; the first one found is the study's. Its ``[database]`` table names the
participants' database and the simulations' one::

    [database]
    url = "sqlite:///data/soclab.sqlite"            # the participants' data
    simulations = "sqlite:///data/soclab-sim.sqlite"  # paper, simulate, replay --model, recover

A relative SQLite path is relative to the project file's folder, so ``soclab play``
started from a sub-folder writes to the same file. ``soclab db init`` writes this file
(``--project``, or when no database was chosen at all). Both keys are optional; a bad
file, key or value is ``BadInput`` naming the file, the key and the value.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from soclab.common.errors import BadInput

FILE_NAME = "soclab.toml"
#: Keys of ``[database]`` and what each one names.
KEYS = {"url": "the participants' database", "simulations": "the simulations' database"}


@dataclass(frozen=True)
class ProjectFile:
    """A parsed ``soclab.toml``: its path and the addresses it names (relative paths resolved)."""

    path: Path
    url: str | None
    simulations: str | None

    @property
    def folder(self) -> Path:
        return self.path.parent


def find(start: Path | None = None) -> Path | None:
    """The nearest ``soclab.toml`` in ``start`` (default: the working directory) or above it."""
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        candidate = folder / FILE_NAME
        if candidate.is_file():
            return candidate
    return None


def load(path: Path) -> ProjectFile:
    """Parse ``path``; ``BadInput`` naming the file, key and value on anything wrong."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"project file {path}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"project file {path}: not valid TOML ({exc})") from None
    table = doc.get("database", {})
    if not isinstance(table, dict):
        raise BadInput(f"project file {path}: [database] must be a table, got {table!r}")
    unknown = sorted(set(table) - set(KEYS))
    if unknown:
        raise BadInput(
            f"project file {path}: [database] has unknown key {unknown[0]!r} "
            f"(keys: {', '.join(KEYS)})"
        )
    values: dict[str, str | None] = {}
    for key in KEYS:
        value = table.get(key)
        if value is not None and (not isinstance(value, str) or not value.strip()):
            raise BadInput(
                f"project file {path}: [database] {key} must be a database URL, got {value!r}"
            )
        values[key] = None if value is None else _anchored(value.strip(), path.parent)
    return ProjectFile(path=path, url=values["url"], simulations=values["simulations"])


def discover(start: Path | None = None) -> ProjectFile | None:
    """The project file governing ``start`` (default: the working directory), if any."""
    path = find(start)
    return None if path is None else load(path)


def _anchored(url: str, folder: Path) -> str:
    """A relative SQLite path made relative to the project file's folder."""
    if url.startswith("sqlite:///") and not url.startswith("sqlite:////"):
        rest = url[len("sqlite:///") :]
        if rest and rest != ":memory:" and not Path(rest).expanduser().is_absolute():
            return f"sqlite:///{(folder / rest).resolve()}"
        return url
    if "://" not in url and not Path(url).expanduser().is_absolute():
        return str((folder / url).resolve())
    return url


def write(folder: Path, url: str, simulations: str) -> Path:
    """Write ``folder/soclab.toml`` naming both databases; refuses to overwrite one."""
    path = folder / FILE_NAME
    if path.exists():
        raise BadInput(f"project file {path} exists already; edit it to change the databases")
    url, simulations = _relative(url, folder), _relative(simulations, folder)
    text = (
        "# soclab project file: every soclab command started in this folder or below it\n"
        "# uses these databases (relative SQLite paths are relative to this folder).\n"
        "[database]\n"
        f"url = {_toml_string(url)}\n"
        f"simulations = {_toml_string(simulations)}\n"
    )
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInput(f"project file {path}: cannot be written ({exc.strerror or exc})") from None
    return path


def _relative(url: str, folder: Path) -> str:
    """A SQLite file inside ``folder`` as a path relative to it (the folder may move)."""
    if not url.startswith("sqlite:////"):
        return url
    path = Path(url[len("sqlite:///") :])
    try:
        return f"sqlite:///{path.relative_to(folder.resolve()).as_posix()}"
    except ValueError:
        return url


def _toml_string(value: str) -> str:
    import json

    return json.dumps(value)  # a JSON string is a valid TOML basic string


__all__ = ["FILE_NAME", "ProjectFile", "discover", "find", "load", "write"]
