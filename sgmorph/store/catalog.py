"""The DuckDB catalog: views `episodes`, `steps`, `morphologies`, `models`, `proposals` over
the committed files of one listing, and the read-only query gate.

Two locks guard `store query`: only SELECT/EXPLAIN statements pass the statement check,
and the connection is switched to `enable_external_access = false` (with the store root
as its only allowed directory) after the views are created, so even a SELECT cannot read
or write files outside the store, ATTACH, COPY or load extensions.

DuckDB does not verify Parquet page checksums, so before a query runs, every file of each
view the query names is checked once (`verify_views`): a steps file against the sha256 its
episodes file recorded, the other (small) files by reading them with pyarrow, which checks
page checksums.
"""

from __future__ import annotations

import csv
import json
import re
import threading
from pathlib import Path
from typing import Callable, TypeVar

import duckdb
import pyarrow as pa

from sgmorph.errors import StoreError
from sgmorph.outputs import write_atomic
from sgmorph.store.files import HINT, DamagedFileError, first_line, open_parquet, verify_file, verify_steps
from sgmorph.store.labels import LABELS_SQL
from sgmorph.store.listing import Listing
from sgmorph.store.schema import TABLES, table_schema

READ_ONLY = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}
VIEW_RE = re.compile(r"\b(" + "|".join(TABLES) + r")\b", re.IGNORECASE)
LABELS_RE = re.compile(r"\blabels\b", re.IGNORECASE)
BATCH_ROWS = 64 * 1024
T = TypeVar("T")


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
    """An in-memory DuckDB connection with the five views and the labels view over episodes
    (sgmorph.store.labels), locked to reading the store."""
    for path in (p for t in TABLES for p in listing.files(t)):
        if path.is_dir():  # DuckDB would say only "No files found"
            open_parquet(path)
    con = duckdb.connect(":memory:")
    try:
        for table in TABLES:  # binding a view reads the footer of each of its files
            con.execute(f"CREATE VIEW {table} AS {_view_sql(table, listing.files(table))}")
        con.execute(f"CREATE VIEW labels AS {LABELS_SQL}")  # evaluated designs, over episodes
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


def check_read_only(sql: str, con: duckdb.DuckDBPyConnection) -> None:
    """Refuse anything but one SELECT/EXPLAIN statement, naming what was refused. The SQL is
    parsed by the catalog's connection `con` (duckdb's module-level parser starts a database of
    its own, 20 ms of every `store query`)."""
    try:
        statements = con.extract_statements(sql)
    except duckdb.Error as exc:
        raise StoreError(f"store query: cannot parse SQL: {first_line(exc)}") from None
    if len(statements) != 1:
        raise StoreError(f"store query runs exactly one statement, got {len(statements)}")
    kind = statements[0].type
    if kind not in READ_ONLY:
        name = kind.name.replace("_STATEMENT", "")
        if name == "LOAD":
            name = "INSTALL/LOAD"
        raise StoreError(f"store query is read-only: {name} statements are refused (use SELECT)")


def verify_views(listing: Listing, sql: str) -> None:
    """Check every file of the views `sql` names (DamagedFileError), each once per listing:
    steps files against the sha256 their episodes files recorded, the others by their page
    checksums. A name in a string or comment only costs a needless check."""
    named = {name.lower() for name in VIEW_RE.findall(sql)}
    if LABELS_RE.search(sql):
        named.add("episodes")  # the labels view reads the episodes files
    for table in sorted(named):
        pairs: list[tuple[Path, Path | None]] = (
            [(s, e) for part in listing.partitions.values() for e, s in zip(part.episodes, part.steps)]
            if table == "steps" else [(f, None) for f in listing.files(table)])
        for path, episodes in pairs:
            if path in listing.verified:
                continue
            if episodes is None:
                verify_file(path)
            else:
                verify_steps(episodes, path)
            listing.verified.add(path)


def run_query(con: duckdb.DuckDBPyConnection, listing: Listing, sql: str,
              consume: Callable[[pa.RecordBatchReader], T], timeout: float | None = None) -> T:
    """consume(the result's record batches) of a read-only query over the views of `listing`,
    interrupted after `timeout` seconds; our errors for refused, failing or timed-out SQL
    and for damaged files."""
    check_read_only(sql, con)
    verify_views(listing, sql)
    timer = threading.Timer(timeout, con.interrupt) if timeout is not None else None
    try:
        if timer is not None:
            timer.start()
        result = con.sql(sql)
        reader = result.to_arrow_reader(BATCH_ROWS) if result is not None else pa.RecordBatchReader.from_batches(pa.schema([]), [])
        return consume(reader)
    except duckdb.InterruptException:
        raise StoreError(f"store query stopped: it ran longer than its timeout of {timeout:g} s") from None
    except duckdb.IOException:
        raise  # a file of the listing went away (compaction): the Store retries on a fresh listing
    except duckdb.PermissionException as exc:
        raise StoreError(f"store query may only read the store's tables: {first_line(exc)}") from None
    except duckdb.Error as exc:
        raise query_error(exc, listing) from None
    finally:
        if timer is not None:
            timer.cancel()


def write_csv(reader: pa.RecordBatchReader, path: Path) -> int:
    """Every row of `reader` as a CSV file at `path` (written atomically); return the row count.
    Lists and structs are written as JSON, times in ISO 8601, nulls as empty cells."""
    rows = 0

    def write(tmp: Path) -> None:
        nonlocal rows
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(reader.schema.names)
            for batch in reader:
                out.writerows([_csv_cell(v) for v in row.values()] for row in batch.to_pylist())
                rows += batch.num_rows

    write_atomic(path, write)
    return rows


def _csv_cell(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, dict)):
        return json.dumps(value, default=str)
    if hasattr(value, "isoformat"):
        return value.isoformat()  # type: ignore[attr-defined]
    return value


def query_error(exc: duckdb.Error, listing: Listing) -> StoreError:
    """A damaged file when DuckDB could not read a file of the store (it names the file in an
    invalid-input or I/O error), else the query's own error (bad SQL stays bad SQL)."""
    line = first_line(exc)
    path = _named_file(exc, listing) if isinstance(exc, (duckdb.InvalidInputException, duckdb.IOException)) else None
    if path:
        return DamagedFileError(path, line)
    if type(exc) is duckdb.Error:  # none of DuckDB's SQL errors: its Parquet reader's libraries failed
        return StoreError(f"store query failed: {line} (a store file may be damaged; {HINT})")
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
            open_parquet(path).close()
        except DamagedFileError:
            return path
    return None
