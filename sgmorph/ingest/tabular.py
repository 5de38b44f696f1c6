"""Reader for CSV and Parquet tables (pyarrow): one row per sample, one column per field."""

from __future__ import annotations

from pathlib import Path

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


def read_table(path: Path, mapping: Mapping, needs: dict[str, Need]) -> list[Segment]:
    """Read the needed columns of one CSV or Parquet file into one segment."""
    extra = set(needs) - {TABLE}
    if extra:
        raise ImportDataError(f"{mapping.path}: a table has no topics, but the mapping names {', '.join(sorted(extra))}")
    columns = sorted(needs[TABLE].fields)
    try:
        if path.suffix.lower() == ".csv":
            table = pacsv.read_csv(path)
        else:
            table = pq.read_table(path)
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
    for name in columns:
        col = table.column(name)
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            if name != mapping.split_field:
                raise ImportDataError(f"{path}: column '{name}' holds text, not numbers")
            fields[name] = np.unique(col.to_numpy(zero_copy_only=False), return_inverse=True)[1]
        else:
            fields[name] = col.cast(pa.float64()).to_numpy(zero_copy_only=False)  # empty cells and 'NaN' -> NaN
    time_ns = None
    if mapping.time_field is not None:
        fields.pop(mapping.time_field)
        time_ns = to_ns(table.column(mapping.time_field).to_numpy(zero_copy_only=False), mapping.time_factor_ns)
    return [Segment(str(path), {TABLE: Stream(TABLE, time_ns, fields)})]
