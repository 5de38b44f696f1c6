"""Table schemas of the store, loaded from schemas/<table>.schema.json.

Each JSON file lists the columns of one table with a type string; sizes of fixed-size
lists are written in terms of the morphology ("5", "N", "2N"). `arrow_schema` turns a
table schema into the Arrow schema of one morphology; `check_table` compares a table
read from a file with it and names every column that differs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

import pyarrow as pa

from sgmorph.errors import StoreError

TABLES = ("episodes", "steps", "morphologies", "models", "proposals")
META_TABLE = b"sgmorph.table"
META_VERSION = b"sgmorph.schema_version"

_SCALARS: dict[str, pa.DataType] = {
    "string": pa.string(),
    "bool": pa.bool_(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "timestamp[ns, UTC]": pa.timestamp("ns", tz="UTC"),
}
_DUCKDB: dict[str, str] = {
    "string": "VARCHAR",
    "bool": "BOOLEAN",
    "int32": "INTEGER",
    "int64": "BIGINT",
    "float32": "FLOAT",
    "float64": "DOUBLE",
    "timestamp[ns, UTC]": "TIMESTAMP WITH TIME ZONE",
}


@dataclass(frozen=True)
class Column:
    name: str
    type: str
    nullable: bool
    size: str | None = None

    def value_type(self) -> str:
        """The element type of a list column ('float32' of 'list<float32>'), else the type."""
        if "<" in self.type:
            return self.type[self.type.index("<") + 1 : -1]
        return self.type

    def arrow_type(self, num_nodes: int | None) -> pa.DataType:
        if self.type.startswith("fixed_size_list<"):
            if num_nodes is None:
                raise ValueError(f"column {self.name}: a fixed-size list needs the number of nodes")
            return pa.list_(_SCALARS[self.value_type()], list_size=resolve_size(self.size or "", num_nodes))
        if self.type.startswith("list<"):
            return pa.list_(_SCALARS[self.value_type()])
        return _SCALARS[self.type]

    def duckdb_type(self) -> str:
        if "list<" in self.type:
            return _DUCKDB[self.value_type()] + "[]"
        return _DUCKDB[self.type]


@dataclass(frozen=True)
class TableSchema:
    table: str
    version: str
    partitioning: tuple[str, ...]
    columns: tuple[Column, ...]

    @property
    def major(self) -> int:
        return int(self.version.split(".")[0])

    def arrow_schema(self, num_nodes: int | None = None) -> pa.Schema:
        """Arrow schema of this table (for one morphology of `num_nodes` nodes where sizes depend on it)."""
        fields = [pa.field(c.name, c.arrow_type(num_nodes), nullable=c.nullable) for c in self.columns]
        meta = {META_TABLE: self.table.encode(), META_VERSION: self.version.encode()}
        return pa.schema(fields, metadata=meta)

    def empty_select(self) -> str:
        """A DuckDB SELECT with this table's columns and no rows (the view of an empty store)."""
        cols = [f"CAST(NULL AS {c.duckdb_type()}) AS {quote(c.name)}" for c in self.columns]
        cols += [f"CAST(NULL AS VARCHAR) AS {p}" for p in self.partitioning]
        return f"SELECT {', '.join(cols)} WHERE false"


def resolve_size(size: str, num_nodes: int) -> int:
    """'5' -> 5, 'N' -> num_nodes, '2N' -> 2 * num_nodes."""
    if size.endswith("N"):
        return int(size[:-1] or 1) * num_nodes
    return int(size)


def quote(name: str) -> str:
    """A SQL identifier in double quotes (our column names contain dots)."""
    return '"' + name.replace('"', '""') + '"'


@lru_cache(maxsize=None)
def table_schema(table: str) -> TableSchema:
    """The schema of one of TABLES, from schemas/<table>.schema.json."""
    raw: dict[str, Any] = json.loads(
        resources.files("sgmorph_schemas").joinpath(f"{table}.schema.json").read_text()
    )
    cols = tuple(
        Column(c["name"], c["type"], bool(c["nullable"]), c.get("size")) for c in raw["columns"]
    )
    return TableSchema(raw["table"], raw["schema_version"], tuple(raw["partitioning"]), cols)


FLAT_TABLES = tuple(t for t in TABLES if not table_schema(t).partitioning)
"""The tables kept in one folder (models, proposals); the others are partitioned by family and morphology."""


def check_version(table: str, metadata: dict[bytes, bytes] | None, where: str) -> None:
    """Refuse a file whose table or schema major version this sgmorph does not know."""
    meta = metadata or {}
    got_table = meta.get(META_TABLE, b"").decode()
    got_version = meta.get(META_VERSION, b"").decode()
    if got_table != table:
        raise StoreError(f"{where}: not an sgmorph {table} file (table metadata {got_table or 'missing'!r})")
    known = table_schema(table)
    if not got_version or got_version.split(".")[0] != str(known.major):
        raise StoreError(
            f"{where}: {table} schema version {got_version or 'missing'}; this sgmorph reads "
            f"{known.major}.x — upgrade sgmorph to read this store"
        )


def check_table(table: str, schema: pa.Schema, where: str, num_nodes: int | None = None) -> list[str]:
    """Problems of a file's Arrow schema against the table schema, each naming the file and column."""
    problems: list[str] = []
    try:
        check_version(table, schema.metadata, where)
    except StoreError as exc:
        return [str(exc)]
    want = table_schema(table).arrow_schema(num_nodes)
    for field in want:
        if field.name not in schema.names:
            problems.append(f"{where}: column {field.name!r} is missing")
            continue
        got = schema.field(field.name)
        if not got.type.equals(field.type):
            problems.append(f"{where}: column {field.name!r} has type {got.type}, expected {field.type}")
    for name in schema.names:
        if name not in want.names:
            problems.append(f"{where}: column {name!r} is not in the {table} schema")
    return problems
