"""Shared test setup: headless SDL, and paths to the shared reference data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# pygame must never try to open a real display or audio device in tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
COMPAS_DIR = SHARED / "compas-levels"


@pytest.fixture
def compas_dir() -> Path:
    """The original project's level files; tests using them skip when absent."""
    if not COMPAS_DIR.is_dir():
        pytest.skip(f"COMPAS level files not found at {COMPAS_DIR}")
    return COMPAS_DIR
