"""Provenance stamped on every session and fit: software version, git commit, config hash.

A run is only reproducible if we know which code and which configuration made it.
The config hash is the SHA-256 of the configuration's canonical JSON (sorted keys,
no whitespace, numpy values as plain numbers), so equal configurations hash equal
on every machine.
"""

from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

from soclab.data.jsonutil import dumps_canonical

REPO_DIR = Path(__file__).resolve().parents[1]


@functools.cache
def software_version() -> str:
    """The installed soclab version (``0+unknown`` when not installed)."""
    try:
        return metadata.version("soclab")
    except metadata.PackageNotFoundError:
        return "0+unknown"


@functools.cache
def git_commit() -> str | None:
    """The git commit of the source tree soclab runs from, or None outside a checkout."""
    if not (REPO_DIR / ".git").exists():
        return None
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO_DIR), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if len(sha) == 40 else None


def config_hash(config: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of ``config``."""
    return hashlib.sha256(dumps_canonical(config).encode()).hexdigest()
