"""Rows that could not reach the database are saved to a file, never dropped.

If the writer still holds rows when a :class:`~data.recorder.Recorder` closes
(the server stayed down, the disk stayed full, a table vanished), :func:`dump`
writes them as JSON to ``soclab-rescue/`` in the working directory (or the
system temp directory if that is not writable), and the ``RecordingError`` names
the file. :func:`restore` inserts such a file into a database once it works again
(``python -m data.rescue FILE [URL]``).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from soclab.data.jsonutil import to_jsonable
from soclab.data.preflight import open_for_recording
from soclab.data.schema import Event, ProbeResponse
from soclab.data.writer import FRAME_COLUMNS, MODEL_FRAME_COLUMNS, bulk_insert
from sqlalchemy import insert

RESCUE_DIR = "soclab-rescue"


def dump(buffers: Any, where: str) -> Path:
    """Write the writer's unwritten rows to a new rescue file; returns its path."""
    doc = {
        "database": where,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "frame": {"columns": list(FRAME_COLUMNS), "rows": to_jsonable(buffers.frames)},
        "model_frame": {
            "columns": list(MODEL_FRAME_COLUMNS),
            "rows": to_jsonable(buffers.model_frames),
        },
        "event": to_jsonable(buffers.events),
        "probe_response": to_jsonable(buffers.probes),
    }
    name = f"rescue-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{os.getpid()}.json"
    for base in (Path.cwd() / RESCUE_DIR, Path(tempfile.gettempdir()) / RESCUE_DIR):
        try:
            base.mkdir(parents=True, exist_ok=True)
            path = base / name
            path.write_text(json.dumps(doc))
            return path
        except OSError:
            continue
    raise OSError(f"cannot write a rescue file for {where} anywhere")


def restore(path: str | Path, url: str | None = None) -> dict[str, int]:
    """Insert a rescue file's rows into ``url`` (default: the usual resolution)."""
    doc = json.loads(Path(path).read_text())
    _, engine = open_for_recording(url)
    counts: dict[str, int] = {}
    try:
        with engine.begin() as conn:
            for table in ("frame", "model_frame"):
                rows = [tuple(r) for r in doc[table]["rows"]]
                if rows:
                    bulk_insert(conn, table, doc[table]["columns"], rows)
                counts[table] = len(rows)
            for table, model in (("event", Event), ("probe_response", ProbeResponse)):
                if doc[table]:
                    conn.execute(insert(model), doc[table])
                counts[table] = len(doc[table])
    finally:
        engine.dispose()
    return counts


if __name__ == "__main__":
    import sys

    print(restore(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None))
