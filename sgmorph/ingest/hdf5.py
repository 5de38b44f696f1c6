"""Reader for HDF5 files (h5py): D4RL-style top-level arrays (observations, actions,
rewards, terminals, timeouts) or Minari-style episode groups (one group per episode)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sgmorph.errors import ImportDataError
from sgmorph.ingest.mapping import Mapping
from sgmorph.ingest.recording import TABLE, Need, Segment, Stream
from sgmorph.ingest.tabular import to_ns


def read_hdf5(path: Path, mapping: Mapping, needs: dict[str, Need]) -> list[Segment]:
    """One segment for a D4RL file; one per episode group (sorted by episode number) for Minari."""
    extra = set(needs) - {TABLE}
    if extra:
        raise ImportDataError(f"{mapping.path}: HDF5 files are read as tables; the mapping names topics {', '.join(sorted(extra))}")
    keys = sorted(needs[TABLE].fields)
    try:
        with h5py.File(path, "r") as f:
            groups = [k for k in f if isinstance(f[k], h5py.Group) and not _holds(f, keys)]
            if _holds(f, keys) or not groups:
                return [_segment(path, f, keys, mapping, None)]
            groups.sort(key=_episode_number)
            return [_segment(path, f[g], keys, mapping, g) for g in groups]
    except OSError as exc:
        raise ImportDataError(f"{path}: cannot read the HDF5 file (truncated or corrupt?): {exc}") from None


def _holds(group: Any, keys: list[str]) -> bool:
    return bool(keys) and all(k in group for k in keys)


def _episode_number(name: str) -> tuple[int, str]:
    digits = "".join(c for c in name if c.isdigit())
    return (int(digits) if digits else -1, name)


def _segment(path: Path, group: Any, keys: list[str], mapping: Mapping, label: str | None) -> Segment:
    where = f"{path}:{label}" if label else str(path)
    fields: dict[str, np.ndarray] = {}
    for key in keys:
        if key not in group:
            known = ", ".join(sorted(group)) or "none"
            raise ImportDataError(f"{where}: no key '{key}' (keys: {known})")
        data = group[key]
        if not isinstance(data, h5py.Dataset):
            raise ImportDataError(f"{where}: '{key}' is a group, not an array (name one of its arrays, e.g. {key}/...)")
        if data.shape == () or data.shape[0] == 0:
            raise ImportDataError(f"{where}: key '{key}' is empty")
        values = data[()]
        if values.ndim > 2:
            raise ImportDataError(f"{where}: key '{key}' has shape {values.shape}; expected [rows] or [rows, columns]")
        fields[key] = values if key == mapping.time_field else values.astype(np.float64)
    time_ns = None
    if mapping.time_field is not None:
        time_ns = to_ns(fields.pop(mapping.time_field), mapping.time_factor_ns)
    return Segment(str(path), {TABLE: Stream(TABLE, time_ns, fields)}, label)
