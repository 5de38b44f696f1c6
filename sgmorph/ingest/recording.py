"""What every reader produces: segments (one per file or HDF5 episode group) of named
streams (a ROS topic, or the single table of a CSV/Parquet/HDF5 file), each a set of
numeric fields sampled at the stream's timestamps."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sgmorph.errors import ImportDataError
from sgmorph.ingest.mapping import Mapping, Signal

TABLE = ""
"""Name of the one stream of a table-like file (CSV, Parquet, an HDF5 file or group)."""


@dataclass
class Stream:
    """One topic or table. `time_ns` is None when rows are consecutive steps at the control
    rate. `fields` are arrays [n] or [n, k]; `names[f]` names the k elements of field f
    (sensor_msgs/JointState.name); `text[f]` holds, by row, the cells of a table column that are
    text, not numbers (NaN in `fields`)."""

    name: str
    time_ns: np.ndarray | None
    fields: dict[str, np.ndarray]
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)
    text: dict[str, dict[int, str]] = field(default_factory=dict)


@dataclass
class Segment:
    """The streams of one file (or one HDF5 episode group, `label`)."""

    file: str
    streams: dict[str, Stream]
    label: str | None = None

    @property
    def start_ns(self) -> int:
        """The earliest timestamp of any stream (0 when rows are steps); messages give times from it."""
        starts = [int(s.time_ns[0]) for s in self.streams.values() if s.time_ns is not None and len(s.time_ns)]
        return min(starts, default=0)

    @property
    def where(self) -> str:
        return self.file if self.label is None else f"{self.file}:{self.label}"


def stream_label(name: str) -> str:
    return f"topic {name}" if name else "the table"


@dataclass(frozen=True)
class Need:
    """Fields a reader must load from one stream."""

    fields: frozenset[str]
    by_name: frozenset[str]  # fields whose elements are picked by a joint name


def signals(mapping: Mapping) -> list[Signal]:
    """Every signal the mapping reads, in a fixed order."""
    out = [mapping.global_signals[k] for k in mapping.global_signals]
    for node in mapping.nodes.values():
        out += [s for s in (node.position, node.velocity, node.command) if s is not None]
    out += [s for s in (mapping.reward, mapping.terminated) if s is not None]
    return out


def needs(mapping: Mapping) -> dict[str, Need]:
    """Stream name -> the fields to load (readers decode only these)."""
    fields: dict[str, set[str]] = {}
    by_name: dict[str, set[str]] = {}
    for sig in signals(mapping):
        topic = sig.topic or TABLE
        wanted = set(sig.fields) if sig.fields else {sig.field}
        fields.setdefault(topic, set()).update(w for w in wanted if w)
        if sig.joint is not None:
            by_name.setdefault(topic, set()).add(sig.field or "")
    if mapping.split_field:
        fields.setdefault(mapping.split_topic or TABLE, set()).add(mapping.split_field)
    for flag in mapping.flags:
        fields.setdefault(mapping.split_topic or TABLE, set()).add(flag)
    if mapping.time_field:
        for topic in fields:
            fields[topic].add(mapping.time_field)
    return {t: Need(frozenset(f), frozenset(by_name.get(t, ()))) for t, f in fields.items()}


def lookup(segment: Segment, sig: Signal, name: str | None = None) -> tuple[Stream, np.ndarray]:
    """The raw values [n] of a signal (or of one of its `fields`, `name`) and its stream."""
    topic = sig.topic or TABLE
    stream = segment.streams.get(topic)
    if stream is None:
        raise ImportDataError(f"{segment.where}: no {stream_label(topic)} (needed by {sig.where})")
    key = name or sig.field or ""
    values = stream.fields.get(key)
    if values is None:
        known = ", ".join(sorted(stream.fields)) or "none"
        raise ImportDataError(f"{segment.where}: {stream_label(topic)} has no field '{key}' (needed by {sig.where}; fields: {known})")
    if sig.joint is not None and key in stream.names:
        names = stream.names[key]
        if sig.joint not in names:
            raise ImportDataError(
                f"{segment.where}: {stream_label(topic)}: joint '{sig.joint}' (mapped to {sig.where}) is missing; "
                f"recorded joints: {', '.join(names)}"
            )
        return stream, values[:, names.index(sig.joint)]
    if sig.index is not None:
        if values.ndim != 2 or sig.index >= values.shape[1]:
            width = values.shape[1] if values.ndim == 2 else 1
            raise ImportDataError(
                f"{segment.where}: {stream_label(topic)} field '{key}' has {width} columns, "
                f"but {sig.where} asks for index {sig.index}"
            )
        return stream, values[:, sig.index]
    if values.ndim != 1:
        raise ImportDataError(
            f"{segment.where}: {stream_label(topic)} field '{key}' has {values.shape[1]} columns; "
            f"{sig.where} must name one with 'index'"
        )
    return stream, values


def times(stream: Stream, n: int, rate_hz: float) -> np.ndarray:
    """Timestamps (int64 ns) of a stream's first n rows; rows are steps if it has none."""
    if stream.time_ns is not None:
        return stream.time_ns[:n]
    return np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
