"""Export the database as tidy tables (one file per table) and load such an export back.

``soclab db export --format csv|parquet --out DIR`` writes ``participant``,
``session``, ``run``, ``frame``, ``model_frame``, ``event``, ``probe_response``,
``fit`` and a per-run ``run_summary`` (see :func:`data.read.run_summary`), plus
``manifest.json`` with row counts, schema revision and software version.

JSON columns are written as JSON text and timestamps as ISO-8601 UTC, so the
files open anywhere (R, Excel, pandas). :func:`load_export` reads them back into
DataFrames with the same dtypes as :mod:`data.read`, so an export round trip
gives the same rows. Frames are streamed in chunks, so exporting a large
database does not need it to fit in memory.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from soclab.common.errors import BadInput
from soclab.data import read
from soclab.data.db import describe_error, display_url
from soclab.data.jsonutil import dumps_json
from soclab.data.migrate import current_revision
from soclab.data.provenance import software_version
from soclab.data.schema import TABLES, Base
from sqlalchemy import Engine, select
from sqlalchemy.exc import DBAPIError

FORMATS = ("csv", "parquet")
CHUNK_ROWS = 200_000


def export(
    db: read.DbLike = None, out: str | Path = "out/export", fmt: str = "csv"
) -> dict[str, Path]:
    """Write every table and the run summary to ``out``; returns table name → file."""
    if fmt not in FORMATS:
        raise BadInput(f"export format {fmt!r} is not one of {', '.join(FORMATS)}")
    out_dir = Path(out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"export directory {out_dir}: {exc.strerror or exc}") from None
    engine = read.engine_for(db)
    written: dict[str, Path] = {}
    counts: dict[str, int] = {}
    for name in TABLES:
        path = out_dir / f"{name}.{fmt}"
        try:
            counts[name] = _write_table(engine, name, path, fmt)
        except DBAPIError as exc:  # a corrupt file: one line, not a traceback
            raise BadInput(
                f"database {display_url(engine.url)}: table {name}: {describe_error(exc)}"
            ) from None
        except ValueError as exc:  # a JSON column whose text no longer parses
            raise BadInput(
                f"database {display_url(engine.url)}: table {name}: stored value is invalid ({exc})"
            ) from None
        written[name] = path
    summary = read.run_summary(engine)
    path = out_dir / f"run_summary.{fmt}"
    _write_frame(summary, path, fmt, kinds=read.RUN_SUMMARY_KINDS)
    written["run_summary"] = path
    counts["run_summary"] = len(summary)
    with engine.connect() as conn:
        revision = current_revision(conn)
    manifest = {
        "format": fmt,
        "schema_revision": revision,
        "software_version": software_version(),
        "rows": counts,
        "files": {k: v.name for k, v in written.items()},
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return written


def _write_table(engine: Engine, name: str, path: Path, fmt: str) -> int:
    tbl = Base.metadata.tables[name]
    kinds = read.column_kinds(tbl)
    stmt = select(*tbl.columns).order_by(*tbl.primary_key.columns)
    total = 0
    writer: pq.ParquetWriter | None = None
    schema = _arrow_schema(kinds) if fmt == "parquet" else None
    first = True
    with engine.connect() as conn:
        result = conn.execute(stmt.execution_options(yield_per=CHUNK_ROWS))
        keys = list(result.keys())
        for chunk in result.partitions(CHUNK_ROWS):
            df = read.coerce(pd.DataFrame(chunk, columns=keys), kinds)
            total += len(df)
            df = _to_text_json(df, kinds)
            if fmt == "csv":
                df.to_csv(path, mode="w" if first else "a", header=first, index=False)
            else:
                tbl_arrow = pa.Table.from_pandas(df, schema=schema, preserve_index=False)
                if writer is None:
                    writer = pq.ParquetWriter(path, tbl_arrow.schema)
                writer.write_table(tbl_arrow)
            first = False
    if first:  # an empty table still gets a file with its header
        empty = _to_text_json(read.coerce(pd.DataFrame(columns=keys), kinds), kinds)
        if fmt == "csv":
            empty.to_csv(path, index=False)
        else:
            pq.write_table(pa.Table.from_pandas(empty, schema=schema, preserve_index=False), path)
    if writer is not None:
        writer.close()
    return total


def _arrow_schema(kinds: dict[str, str]) -> pa.Schema:
    types = {
        "int": pa.int64(),
        "Int": pa.int64(),
        "float": pa.float64(),
        "bool": pa.bool_(),
        "datetime": pa.timestamp("us", tz="UTC"),
        "json": pa.string(),
        "str": pa.string(),
    }
    return pa.schema([(name, types[kind]) for name, kind in kinds.items()])


def _to_text_json(df: pd.DataFrame, kinds: dict[str, str]) -> pd.DataFrame:
    out = df.copy()
    for name, kind in kinds.items():
        if kind == "json" and name in out:
            out[name] = pd.Series(
                [None if v is None else dumps_json(v) for v in out[name]],
                index=out.index,
                dtype=object,
            )
    return out


def _write_frame(df: pd.DataFrame, path: Path, fmt: str, kinds: dict[str, str]) -> None:
    df = _to_text_json(df, kinds)
    if fmt == "csv":
        df.to_csv(path, index=False)
    else:
        df.to_parquet(path, index=False)


def load_export(directory: str | Path) -> dict[str, pd.DataFrame]:
    """Read an export back: table name → DataFrame with :mod:`data.read` dtypes."""
    base = Path(directory)
    manifest_path = base / "manifest.json"
    if not manifest_path.exists():
        raise BadInput(f"{base}: no manifest.json, not a soclab export")
    manifest = json.loads(manifest_path.read_text())
    fmt = manifest["format"]
    out: dict[str, pd.DataFrame] = {}
    for name, filename in manifest["files"].items():
        path = base / filename
        kinds = read.RUN_SUMMARY_KINDS if name == "run_summary" else read.table_kinds(name)
        df = _read_file(path, fmt, kinds)
        for col, kind in kinds.items():
            if kind == "json" and col in df:
                df[col] = pd.Series(
                    [_json_or_none(v) for v in df[col]], index=df.index, dtype=object
                )
        out[name] = read.coerce(df, {k: v for k, v in kinds.items() if v != "json"})
    return out


def _read_file(path: Path, fmt: str, kinds: dict[str, str]) -> pd.DataFrame:
    if fmt == "parquet":
        return pd.read_parquet(path)
    text_cols = {c: "str" for c, k in kinds.items() if k in ("str", "json")}
    return pd.read_csv(path, dtype=text_cols, keep_default_na=True)


def _json_or_none(v: Any) -> Any:
    if v is None or (isinstance(v, float) and v != v):
        return None
    return json.loads(v)
