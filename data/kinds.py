"""The canonical pandas dtypes of the schema's columns.

Column types are fixed by the schema, not by what the driver happens to return, so
that readers (:mod:`data.read`) and the export (:mod:`data.export`) give the same
frames on SQLite and PostgreSQL and after a round trip: integers ``int64``
(``Int64`` when nullable), floats ``float64``, booleans ``bool``, text pandas ``str``,
timestamps tz-aware UTC, JSON columns Python objects (dict/list/None).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from soclab.common.errors import BadInput
from soclab.data.schema import Base
from sqlalchemy import JSON, BigInteger, Boolean, DateTime, Float, Integer, SmallInteger, Table
from sqlalchemy.sql.type_api import TypeEngine


def _base_type(t: TypeEngine[Any]) -> TypeEngine[Any]:
    return getattr(t, "impl_instance", None) or t


def column_kinds(table: Table) -> dict[str, str]:
    """Map each column to one of int, Int, float, bool, datetime, json, str."""
    kinds: dict[str, str] = {}
    for col in table.columns:
        t = _base_type(col.type)
        if isinstance(t, JSON):
            kinds[col.name] = "json"
        elif isinstance(t, Boolean):
            kinds[col.name] = "bool"
        elif isinstance(t, (Integer, BigInteger, SmallInteger)):
            kinds[col.name] = "Int" if col.nullable else "int"
        elif isinstance(t, Float):
            kinds[col.name] = "float"
        elif isinstance(t, DateTime):
            kinds[col.name] = "datetime"
        else:
            kinds[col.name] = "str"
    return kinds


def coerce(df: pd.DataFrame, kinds: dict[str, str]) -> pd.DataFrame:
    """Give ``df``'s known columns their canonical dtypes (see module docstring)."""
    out = df.copy()
    for name, kind in kinds.items():
        if name not in out.columns:
            continue
        s = out[name]
        if kind in ("int", "Int", "float"):
            s = _numeric(name, s, kind)
        if kind == "int":
            out[name] = s.astype("int64")
        elif kind == "Int":
            out[name] = pd.array(s.tolist(), dtype="Int64") if len(s) else s.astype("Int64")
        elif kind == "float":
            out[name] = s.astype("float64")
        elif kind == "bool":
            out[name] = s.map(_as_bool).astype("bool") if s.dtype == object else s.astype("bool")
        elif kind == "datetime":
            out[name] = pd.to_datetime(s, utc=True, format="ISO8601").astype("datetime64[us, UTC]")
        elif kind == "json":
            out[name] = pd.Series([_none_if_na(v) for v in s], index=s.index, dtype=object)
        else:
            out[name] = s.astype("str")
    return out


def _numeric(name: str, s: pd.Series, kind: str) -> pd.Series:
    """``s`` as numbers; a stored value that is not one (a tampered row) is ``BadInput``."""
    if s.dtype.kind in "iufb":
        return s
    num = pd.to_numeric(s, errors="coerce")
    bad = num.isna() & s.notna()
    if kind != "float":
        bad |= num.notna() & (num != num.round())
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise BadInput(
            f"column {name} holds {s.iloc[i]!r} (row {i + 1}), which is not "
            f"{'a number' if kind == 'float' else 'a whole number'}: the database was altered"
        )
    return num


def _as_bool(v: Any) -> bool:
    if isinstance(v, str):
        return v.strip().lower() in ("true", "t", "1")
    return bool(v)


def _none_if_na(v: Any) -> Any:
    if v is None:
        return None
    if isinstance(v, float) and v != v:
        return None
    return v


def table_kinds(name: str) -> dict[str, str]:
    """Canonical column kinds of a schema table by name."""
    return column_kinds(Base.metadata.tables[name])
