"""The DuckDB catalog: views `episodes`, `steps`, `morphologies`, `models`, `proposals` over
the committed files of one listing, and the read-only query gate.

Two locks guard `store query`: only SELECT/EXPLAIN statements pass the statement check,
and the connection is switched to `enable_external_access = false` (with the store root
as its only allowed directory) after the views are created, so even a SELECT cannot read
or write files outside the store, ATTACH, COPY or load extensions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import duckdb
import pyarrow.parquet as pq

from sgmorph.errors import StoreError
from sgmorph.store.files import DamagedFileError, first_line, reading
from sgmorph.store.listing import Listing
from sgmorph.store.schema import TABLES, table_schema

READ_ONLY = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}


def sql_str(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def _view_sql(table: str, files: list[Path]) -> str:
    schema = table_schema(table)
    if not files:
        return schema.empty_select()
    paths = "[" + ", ".join(sql_str(str(p.resolve())) for p in files) + "]"
    hive = "true" if schema.partitioning else "false"
    return (
        f"SELECT * FROM read_parquet({paths}, hive_partitioning = {hive}, "
        "hive_types_autocast = false, union_by_name = true)"
    )


def open_catalog(listing: Listing) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB connection with the five views, locked to reading the store."""
    con = duckdb.connect(":memory:")
    try:
        for table in TABLES:  # binding a view reads the footer of each of its files
            con.execute(f"CREATE VIEW {table} AS {_view_sql(table, listing.files(table))}")
    except duckdb.IOException:
        con.close()
        raise  # a file of the listing went away (compaction): the Store lists again
    except duckdb.Error as exc:
        con.close()
        # The SQL is ours, so a file is at fault. DuckDB names it, except for some damaged footers.
        path = _named_file(exc, listing) or _unreadable_footer(listing)
        if path is None:
            raise StoreError(f"cannot open the store's tables: {first_line(exc)}") from None
        raise DamagedFileError(path, first_line(exc)) from None
    root = str(listing.root.resolve())
    con.execute(f"SET allowed_directories = [{sql_str(root)}]")
    con.execute("SET enable_external_access = false")
    con.execute("SET lock_configuration = true")
    return con


def check_read_only(sql: str) -> None:
    """Refuse anything but one SELECT/EXPLAIN statement, naming what was refused."""
    try:
        statements = duckdb.extract_statements(sql)
    except duckdb.Error as exc:
        raise StoreError(f"store query: cannot parse SQL: {exc}") from None
    if len(statements) != 1:
        raise StoreError(f"store query runs exactly one statement, got {len(statements)}")
    kind = statements[0].type
    if kind not in READ_ONLY:
        name = kind.name.replace("_STATEMENT", "")
        if name == "LOAD":
            name = "INSTALL/LOAD"
        raise StoreError(f"store query is read-only: {name} statements are refused (use SELECT)")


def run_query(con: duckdb.DuckDBPyConnection, listing: Listing, sql: str) -> list[dict[str, Any]]:
    """Rows of a read-only query over the views of `listing` as dicts; our errors for refused or
    failing SQL and for damaged files."""
    check_read_only(sql)
    try:
        result = con.sql(sql)
        return [] if result is None else result.to_arrow_table().to_pylist()
    except duckdb.IOException:
        raise  # a file of the listing went away (compaction): the Store retries on a fresh listing
    except duckdb.PermissionException as exc:
        raise StoreError(f"store query may only read the store's tables: {first_line(exc)}") from None
    except duckdb.Error as exc:
        raise query_error(exc, listing) from None


def query_error(exc: duckdb.Error, listing: Listing) -> StoreError:
    """A damaged file when DuckDB could not read a file of the store (it names the file in an
    invalid-input or I/O error), else the query's own error (bad SQL stays bad SQL)."""
    line = first_line(exc)
    path = _named_file(exc, listing) if isinstance(exc, (duckdb.InvalidInputException, duckdb.IOException)) else None
    if path:
        return DamagedFileError(path, line)
    if type(exc) is duckdb.Error:  # none of DuckDB's SQL errors: its Parquet reader's libraries failed
        return StoreError(f"store query failed: {line} (a store file may be damaged; "
                          "check the store with `sgmorph store validate`)")
    return StoreError(f"store query failed: {line}")


def _named_file(exc: duckdb.Error, listing: Listing) -> Path | None:
    """The file of the listing that a DuckDB error message names (views read resolved paths);
    not one that is gone, which a compaction removed."""
    text = str(exc)
    return next((p for t in TABLES for p in listing.files(t) if str(p.resolve()) in text and p.is_file()), None)


def _unreadable_footer(listing: Listing) -> Path | None:
    """The first file of the listing whose footer pyarrow cannot read (only asked after a failure)."""
    for path in (p for t in TABLES for p in listing.files(t)):
        try:
            with reading(path):
                pq.read_metadata(path)
        except DamagedFileError:
            return path
    return None
