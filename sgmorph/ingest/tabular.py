"""Reader for CSV and Parquet tables (pyarrow): one row per sample, one column per field."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from sgmorph.errors import ImportDataError
from sgmorph.ingest.mapping import Mapping
from sgmorph.ingest.recording import TABLE, Need, Segment, Stream


def to_ns(values: np.ndarray, factor_ns: float) -> np.ndarray:
    """Timestamps in the mapping's unit -> int64 ns (integer ns stay exact)."""
    if np.issubdtype(values.dtype, np.integer) and factor_ns == 1.0:
        return values.astype(np.int64)
    return np.round(values.astype(np.float64) * factor_ns).astype(np.int64)


def load_csv(path: Path) -> pa.Table:
    """The whole CSV file; a row with the wrong number of cells is reported by its line."""
    bad: list[pacsv.InvalidRow] = []

    def refuse(row: pacsv.InvalidRow) -> str:
        bad.append(row)
        return "error"

    try:  # one thread: pyarrow only knows the line of a bad row when it reads in order
        return pacsv.read_csv(path, read_options=pacsv.ReadOptions(use_threads=False),
                              parse_options=pacsv.ParseOptions(invalid_row_handler=refuse))
    except pa.ArrowInvalid:
        if not bad:
            raise
        row = bad[0]
        raise ImportDataError(
            f"{path}: line {row.number}: {row.actual_columns} cells, but the header has {row.expected_columns} "
            "columns (truncated or corrupt?)"
        ) from None


def read_csv(path: Path, mapping: Mapping, needs: dict[str, Need]) -> list[Segment]:
    """Read the needed columns of one CSV file into one segment."""
    return read_table(path, mapping, needs, load_csv)


def read_parquet(path: Path, mapping: Mapping, needs: dict[str, Need]) -> list[Segment]:
    """Read the needed columns of one Parquet file into one segment."""
    return read_table(path, mapping, needs, pq.read_table)


def text_to_numbers(col: pa.ChunkedArray) -> tuple[np.ndarray, dict[int, str]]:
    """A column pyarrow read as text: its numbers (NaN for empty cells and text) and, by row, the cells that
    are not numbers (reported with their episode and time by validate.check_finite)."""
    values = np.full(len(col), np.nan)
    text: dict[int, str] = {}
    for row, cell in enumerate(col.to_pylist()):
        try:
            values[row] = float(cell) if cell else np.nan
        except ValueError:
            text[row] = cell
    return values, text


def read_table(path: Path, mapping: Mapping, needs: dict[str, Need], load: Callable[[Path], pa.Table]) -> list[Segment]:
    """Read the needed columns of one table file (`load`: CSV or Parquet) into one segment."""
    extra = set(needs) - {TABLE}
    if extra:
        raise ImportDataError(f"{mapping.path}: a table has no topics, but the mapping names {', '.join(sorted(extra))}")
    columns = sorted(needs[TABLE].fields)
    try:
        table = load(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ImportDataError(f"{path}: cannot read the table (truncated or corrupt?): {exc}") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise ImportDataError(
            f"{path}: no column {', '.join(repr(c) for c in missing)} (columns: {', '.join(table.column_names)})"
        )
    if table.num_rows == 0:
        raise ImportDataError(f"{path}: the table has no rows")
    fields: dict[str, np.ndarray] = {}
    texts: dict[str, dict[int, str]] = {}
    for name in columns:
        col = table.column(name)
        if pa.types.is_fixed_size_list(col.type):  # a vector per row (LeRobot's observation.state): [rows, width]
            fields[name] = col.combine_chunks().flatten().to_numpy().astype(np.float64).reshape(len(col), -1)
        elif not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
            fields[name] = col.cast(pa.float64()).to_numpy(zero_copy_only=False)  # empty cells and 'NaN' -> NaN
        elif name == mapping.split_field:
            fields[name] = np.unique(col.to_numpy(zero_copy_only=False), return_inverse=True)[1]
        else:
            fields[name], texts[name] = text_to_numbers(col)
            if texts[name] and (name == mapping.time_field or name in mapping.flags):  # they cut episodes: no episode to name
                row, cell = next(iter(texts[name].items()))
                raise ImportDataError(f"{path}: row {row}: column '{name}' holds text {cell!r}, not a number")
    time_ns = None
    if mapping.time_field is not None:
        values = fields.pop(mapping.time_field)
        col = table.column(mapping.time_field)
        if pa.types.is_integer(col.type):  # integer ns stay exact
            values = col.to_numpy(zero_copy_only=False)
        time_ns = to_ns(values, mapping.time_factor_ns)
    return [Segment(str(path), {TABLE: Stream(TABLE, time_ns, fields, text=texts)})]
