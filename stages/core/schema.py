"""Table schemas from schemas/<table>.yaml, checked on every write; writes are atomic."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import polars as pl
import yaml

from stages.core import outputs
from stages.core.errors import ReachcastError, SchemaError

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


def _atomic(path: Path, write: Any) -> None:
    """Write through a run-unique temp file renamed into place (with the open result, if any)."""
    group = outputs.current()
    if group is not None:  # renamed together with the rest of the result
        group.add(path, write)
        return
    with outputs.Staged() as one:
        one.add(path, write)


def _parquet(df: pl.DataFrame, path: Path) -> None:
    """Write Parquet bytes through Python's file I/O, so an OS refusal (disk full, EFBIG) is an
    OSError with its errno (polars reports those as an unspecific "transport error")."""
    with open(path, "wb") as f:
        buf = io.BytesIO()
        df.write_parquet(buf, compression="zstd", statistics=True)
        view = buf.getbuffer()
        for i in range(0, len(view), 1 << 22):
            f.write(view[i : i + (1 << 22)])
    del view


def write_table(df: pl.DataFrame, table: str, path: str | Path) -> Path:
    """Check `df` against its schema and write it as Parquet atomically (temp file + rename)."""
    out = check(df, table)
    p = Path(path)
    _atomic(p, lambda tmp: _parquet(out, tmp))
    return p


def read_json(path: Path) -> Any:
    """Read a JSON input, or raise a ReachcastError naming it."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ReachcastError(f"{path}: cannot read JSON ({err})") from err


def read_parquet(path: Path) -> pl.DataFrame:
    """Read a Parquet input, or raise a ReachcastError naming it."""
    try:
        return pl.read_parquet(path)
    except (OSError, pl.exceptions.PolarsError) as err:
        raise ReachcastError(f"{path}: cannot read Parquet ({err})") from err


def write_json(obj: Any, path: str | Path) -> Path:
    """Write JSON atomically, keys sorted, for byte-identical reruns."""
    p = Path(path)
    text = json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n"
    _atomic(p, lambda tmp: Path(tmp).write_text(text))
    return p


def empty(table: str) -> pl.DataFrame:
    """Return an empty frame with the schema's columns."""
    return pl.DataFrame(schema=load_schema(table).polars())
