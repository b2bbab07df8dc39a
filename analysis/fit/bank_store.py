"""The simulation bank on disk: built once per protocol, shared by every fit of it.

A bank entry is one level's simulated runs at lattice points (analysis/fit/bank.py):
crash and strategy-change counts, drift excursions and probe-answer parts of the R
common-random-number runs of each point. What is in it depends only on

* the **model version**: a hash over the source of everything that computes a
  simulated run and its statistics (:func:`model_key`: the model package with its
  strategy table, the level engine, the shared measures, the bank's statistics of a
  run, analysis/fit/run_stats.py, and its batching of levels,
  analysis/fit/level_group.py), the parameter
  sets the bank simulates (the baseline and a full-model point, by their fields) and
  numpy's version. The package version is not enough while the model changes;
* the **strategy-change measure's settings** (:func:`change_measure`: the step, the
  steps a direction must be kept, the significance), which the bank's counts and the
  participants' counts share; a bank counted at another step is not read, even where
  the source that computes it is the same;
* the **level**: its id (which seeds its CRN streams) and content hash;
* the **CRN seeds** (from the fit's ``--seed`` and ``--sim-reps``) and the lattice.

Not on the participant, nor on the optimiser's settings (they only choose which
points are looked up). Each entry is ``<key>.npz`` (arrays ``index``, ``stats``,
``drift``, ``parts``; the baseline has index (-1, -1)) with ``<key>.json`` beside it,
which records the key's parts in readable form. A changed model or level gives a new
key, so a stale entry is never read; a second fit on the same protocol finds every
point it needs and simulates nothing. Files are written whole and renamed into place,
so a reader never sees half an entry; two fits writing the same entry at once may
each keep only their own new points, never a wrong one.

Where: ``--bank-dir DIR``, else ``$SOCLAB_BANK_DIR``, else ``fit-bank/`` beside the
SQLite database file (``data/fit-bank/`` under the working directory for PostgreSQL).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

#: Environment variable naming the bank directory.
ENV_VAR = "SOCLAB_BANK_DIR"
#: Directory name of the bank beside the database file.
DIR_NAME = "fit-bank"
#: Bumped when the entry format changes.
FORMAT = 1
#: Index stored for the baseline (``None`` in the bank).
BASELINE_INDEX = (-1, -1)

Point = tuple[int, int] | None
#: One point of one level: (R, S) counts, (R,) drift excursions, (R, Q, 2) parts.
Entry = tuple[np.ndarray, np.ndarray, np.ndarray]


def _source_files() -> list[Path]:
    """The files :func:`model_key` hashes, found without importing them (a fit whose
    bank is complete never loads the model)."""
    from importlib.util import find_spec

    files: list[Path] = []
    for pkg in ("soclab.model", "soclab.levels"):
        root = Path(next(iter(find_spec(pkg).submodule_search_locations)))
        files += sorted(root.glob("*.py")) + sorted(root.glob("*.toml"))
    for mod in (
        "soclab.analysis.measures",
        "soclab.analysis.strategy_steps",
        "soclab.analysis.drift_response",
        "soclab.analysis.fit.run_stats",
        "soclab.analysis.fit.level_group",
    ):
        files.append(Path(find_spec(mod).origin))
    return files


@lru_cache(maxsize=1)
def model_key() -> str:
    """Hash of the model version: source of the simulation and its statistics, parameters.

    See the module docstring for what it covers. Computed once per process.
    """
    from soclab.model.params import ModelParams

    h = hashlib.sha256()
    for path in _source_files():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(repr(ModelParams.baseline()).encode())
    h.update(repr(ModelParams.full(k=0.5, threshold=0.5)).encode())
    h.update(np.__version__.encode())
    return h.hexdigest()


def change_measure() -> dict[str, float]:
    """The settings the bank counts strategy changes with (``analysis.measures``: the
    default step, read when the key is made, the hold and the significance)."""
    from soclab.analysis import measures

    return {
        "step_s": float(measures.STEP_S),
        "min_hold": int(measures.MIN_HOLD),
        "significance": float(measures.SIGNIFICANCE),
    }


def default_dir(db: Any = None) -> Path:
    """The bank directory for database ``db`` (module docstring, "Where"): a
    :class:`data.database.Database`, a URL, or None for the participants' database."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    from soclab.data.database import Database, locate
    from soclab.data.db import parse_url

    url = db.url if isinstance(db, Database) else parse_url(locate(db).url)
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        return Path(url.database).expanduser().resolve().parent / DIR_NAME
    return Path.cwd() / "data" / DIR_NAME


class BankStore:
    """A directory of bank entries (module docstring); ``root=None`` keeps them in memory
    (``--no-bank-cache``: shared by the participants of one command, gone after it)."""

    def __init__(self, root: str | Path | None, model: str | None = None) -> None:
        self.root = Path(root) if root is not None else None
        #: the model key (default :func:`model_key`; tests give their own)
        self.model = model or model_key()
        self._memory: dict[str, dict[Point, Entry]] = {}

    def key(self, level_id: str, level_hash: str, seeds: list[int], lattice: int) -> dict:
        """The readable key of one level's entry."""
        return {
            "format": FORMAT,
            "model": self.model,
            "measure": change_measure(),
            "level_id": level_id,
            "level_hash": level_hash,
            "seeds": hashlib.sha256(json.dumps(seeds).encode()).hexdigest(),
            "reps": len(seeds),
            "lattice": lattice,
        }

    @staticmethod
    def name(key: dict) -> str:
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]

    def load(self, key: dict) -> dict[Point, Entry]:
        """The stored points of an entry ({} when there is none or it cannot be read)."""
        if self.root is None:
            return dict(self._memory.get(self.name(key), {}))
        path = self.root / f"{self.name(key)}.npz"
        try:
            with np.load(path) as z:
                index, stats, drift, parts = z["index"], z["stats"], z["drift"], z["parts"]
        except (OSError, KeyError, ValueError):
            return {}
        out: dict[Point, Entry] = {}
        for j, (a, b) in enumerate(index.tolist()):
            pt = None if (a, b) == BASELINE_INDEX else (int(a), int(b))
            out[pt] = (stats[j], drift[j], parts[j])
        return out

    def save(self, key: dict, points: dict[Point, Entry]) -> None:
        """Write an entry with ``points`` and whatever another process stored meanwhile."""
        if not points:
            return
        merged = self.load(key) | points
        if self.root is None:
            self._memory[self.name(key)] = merged
            return
        self.root.mkdir(parents=True, exist_ok=True)
        pts = list(merged)
        index = np.array([BASELINE_INDEX if p is None else p for p in pts], dtype=np.int64)
        arrays = {
            "index": index,
            "stats": np.stack([merged[p][0] for p in pts]),
            "drift": np.stack([merged[p][1] for p in pts]),
            "parts": np.stack([merged[p][2] for p in pts]),
        }
        name = self.name(key)
        _write_atomic(self.root / f"{name}.npz", lambda f: np.savez(f, **arrays))
        manifest = json.dumps(key | {"points": len(pts)}, indent=1, sort_keys=True).encode()
        _write_atomic(self.root / f"{name}.json", lambda f: f.write(manifest))


def _write_atomic(path: Path, write: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
