"""Table schemas from schemas/<table>.yaml, checked on every write; writes are atomic."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import polars as pl
import yaml

from stages.core.errors import SchemaError

SCHEMA_DIR = Path(__file__).resolve().parents[2] / "schemas"

_DTYPES: dict[str, pl.DataType] = {
    "Int8": pl.Int8(),
    "Int16": pl.Int16(),
    "Int32": pl.Int32(),
    "Int64": pl.Int64(),
    "UInt8": pl.UInt8(),
    "UInt16": pl.UInt16(),
    "UInt32": pl.UInt32(),
    "UInt64": pl.UInt64(),
    "Float32": pl.Float32(),
    "Float64": pl.Float64(),
    "Boolean": pl.Boolean(),
    "String": pl.String(),
    "List[Float64]": pl.List(pl.Float64()),
    "List[Float32]": pl.List(pl.Float32()),
    "List[String]": pl.List(pl.String()),
    "List[Int64]": pl.List(pl.Int64()),
}


@dataclass(frozen=True)
class Column:
    """One column: name, dtype (a key of _DTYPES), unit, meaning, whether nulls are allowed."""

    name: str
    dtype: str
    unit: str
    description: str
    nullable: bool = False


@dataclass(frozen=True)
class Schema:
    """A table's declared columns, in order."""

    table: str
    description: str
    columns: tuple[Column, ...]

    def polars(self) -> dict[str, pl.DataType]:
        """Return {column: polars dtype}."""
        return {c.name: _DTYPES[c.dtype] for c in self.columns}


@cache
def load_schema(table: str) -> Schema:
    """Load schemas/<table>.yaml."""
    path = SCHEMA_DIR / f"{table}.yaml"
    raw = yaml.safe_load(path.read_text())
    cols = tuple(Column(**c) for c in raw["columns"])
    bad = [c.dtype for c in cols if c.dtype not in _DTYPES]
    if bad:
        raise SchemaError(table, [f"unknown dtype(s) in schema file: {bad}"])
    return Schema(table=raw["table"], description=raw.get("description", ""), columns=cols)


def check(df: pl.DataFrame, table: str) -> pl.DataFrame:
    """Return `df` with columns in schema order; raise one SchemaError listing every mismatch."""
    schema = load_schema(table)
    want = schema.polars()
    problems: list[str] = []
    for name, dtype in want.items():
        if name not in df.columns:
            problems.append(f"missing column '{name}' ({dtype})")
        elif df.schema[name] != dtype:
            problems.append(f"column '{name}' is {df.schema[name]}, expected {dtype}")
    for name in df.columns:
        if name not in want:
            problems.append(f"unexpected column '{name}'")
    for col in schema.columns:
        if not col.nullable and col.name in df.columns and df[col.name].null_count():
            problems.append(f"column '{col.name}' has {df[col.name].null_count()} null(s)")
    if problems:
        raise SchemaError(table, problems)
    return df.select(list(want))


_UMASK = os.umask(0)
os.umask(_UMASK)


def _atomic(path: Path, write: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_table(df: pl.DataFrame, table: str, path: str | Path) -> Path:
    """Check `df` against its schema and write it as Parquet atomically (temp file + rename)."""
    out = check(df, table)
    p = Path(path)
    _atomic(p, lambda tmp: out.write_parquet(tmp, compression="zstd", statistics=True))
    return p


def write_json(obj: Any, path: str | Path) -> Path:
    """Write JSON atomically, keys sorted, for byte-identical reruns."""
    p = Path(path)
    text = json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n"
    _atomic(p, lambda tmp: Path(tmp).write_text(text))
    return p


def empty(table: str) -> pl.DataFrame:
    """Return an empty frame with the schema's columns."""
    return pl.DataFrame(schema=load_schema(table).polars())
