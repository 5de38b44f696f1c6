"""Checks shared by every reader, run on the raw signals before anything is written. Each
failure is one ImportDataError naming the file, the episode, row and time, and the field."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from sgmorph.errors import ImportDataError
from sgmorph.ingest.mapping import Mapping, Signal
from sgmorph.ingest.recording import Segment, lookup, stream_label
from sgmorph.morphology import Morphology
from sgmorph.morphology.task import GLOBAL_DIM, NODE_DIM, observation_size


@dataclass(frozen=True)
class Place:
    """Where a signal's samples come from, for messages."""

    segment: Segment
    topic: str
    field: str
    sig: Signal
    episode: int
    t0_ns: int

    def where_at(self, row: int, t_ns: int) -> str:
        """The file, episode, row and time of a sample."""
        return f"{self.segment.where}: episode {self.episode}, row {row} (t={(t_ns - self.t0_ns) / 1e9:.3f} s)"

    def at(self, row: int, t_ns: int) -> str:
        """`where_at`, and the field the sample is of."""
        return (f"{self.where_at(row, t_ns)}: "
                f"{f'topic {self.topic} field' if self.topic else 'column'} '{self.field}' ({self.sig.where})")


def time_source(mapping: Mapping, topic: str) -> str:
    """Where a stream's timestamps come from, as the mapping says (to name it in errors)."""
    if mapping.time_field:  # tables and HDF5 (whose groups are streams too)
        return f"time column '{mapping.time_field}'" + (f" of {topic}" if topic else "")
    if mapping.time_source == "header":
        return f"topic {topic} header.stamp (time.source: header)"
    return f"topic {topic} receive time (time.source: bag)"


def check_times(place: Place, t: np.ndarray, first_row: int, source: str) -> None:
    """Timestamps must not go backwards; the error names the time `source`, not a value field."""
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise ImportDataError(
            f"{place.where_at(first_row + i, int(t[i]))}: {source}: timestamp goes backwards by {(t[i - 1] - t[i]) / 1e9:.6f} s"
        )


def check_finite(place: Place, t: np.ndarray, values: np.ndarray, first_row: int) -> None:
    """No NaN or infinite samples (nor table cells holding text, read as NaN)."""
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(len(values), -1).any(axis=1))[0])
        row = first_row + i
        text = place.segment.streams[place.topic].text
        columns = place.sig.fields or (place.sig.field or "",)
        cells = [text[c][row] for c in columns if row in text.get(c, {})]
        if cells:
            raise ImportDataError(f"{place.at(row, int(t[i]))}: holds text {cells[0]!r}, not a number")
        what = "NaN" if np.isnan(values[i]).any() else "infinite"
        raise ImportDataError(f"{place.at(row, int(t[i]))}: value is {what}")


def check_range(place: Place, t: np.ndarray, values: np.ndarray, first_row: int, bounds: tuple[float, float] | None) -> None:
    """Values (after unit conversion) inside the declared range."""
    if bounds is None:
        return
    lo, hi = bounds
    bad = (values < lo) | (values > hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ImportDataError(f"{place.at(first_row + i, int(t[i]))}: value {values[i]:.6g} is outside the declared range [{lo:g}, {hi:g}]")


def check_nodes(mapping: Mapping, morphology: Morphology) -> None:
    """Every graph node is mapped (joint state and action), and nothing else."""
    graph = list(morphology.graph.nodes)
    unknown = [n for n in mapping.nodes if n not in graph]
    if unknown:
        raise ImportDataError(
            f"{mapping.path}: unknown node {', '.join(repr(n) for n in unknown)}: morphology "
            f"{morphology.family}/{morphology.id} has nodes {', '.join(graph)}"
        )
    for part, attr in (("joints", "position"), ("action", "command")):
        missing = [n for n in graph if n not in mapping.nodes or getattr(mapping.nodes[n], attr) is None]
        if missing:
            raise ImportDataError(
                f"{mapping.path}: {part}.nodes: node {', '.join(repr(n) for n in missing)} of "
                f"{morphology.family}/{morphology.id} is not mapped"
            )


def check_unmapped_joints(segment: Segment, topic: str | None, mapped: Iterable[str], ignore: Iterable[str], part: str) -> None:
    """A name-indexed stream holds no joint that the mapping neither maps nor ignores."""
    stream = segment.streams.get(topic or "")
    if stream is None or not stream.names:
        return
    known = set(mapped) | set(ignore)
    names = next(iter(stream.names.values()))
    extra = [n for n in names if n not in known]
    if extra:
        raise ImportDataError(
            f"{segment.where}: {stream_label(stream.name)}: unknown joint {', '.join(repr(n) for n in extra)}: "
            f"map it to a graph node under {part}.nodes or list it under {part}.ignore"
        )


def check_width(segment: Segment, sigs: list[Signal], expected: int, what: str) -> None:
    """A vector field split by index across nodes has one column per node (or per observation element)."""
    fields = {(s.topic or "", s.field) for s in sigs if s.index is not None}
    for topic, name in fields:
        values = segment.streams[topic].fields.get(name) if topic in segment.streams else None
        if values is not None and values.ndim == 2 and values.shape[1] != expected:
            raise ImportDataError(
                f"{segment.where}: {stream_label(topic)} field '{name}' has {values.shape[1]} columns, "
                f"but {what} needs {expected}"
            )


def check_segment(segment: Segment, mapping: Mapping, morphology: Morphology) -> None:
    """The per-file checks: mapped joints present, no unmapped joints, vector widths."""
    nodes = mapping.nodes.values()
    for sig in (s for ns in nodes for s in (ns.position, ns.velocity, ns.command)):
        if sig is not None and sig.joint is not None:
            lookup(segment, sig)  # raises for a mapped joint missing from the recording
    joint_names = {s.joint for ns in nodes for s in (ns.position, ns.velocity) if s and s.joint}
    command_names = {ns.command.joint for ns in nodes if ns.command and ns.command.joint}
    check_unmapped_joints(segment, mapping.joint_topic, joint_names, mapping.joint_ignore, "joints")
    if mapping.action_topic != mapping.joint_topic:
        check_unmapped_joints(segment, mapping.action_topic, command_names, mapping.action_ignore, "action")
    n = morphology.dof
    check_width(segment, [ns.command for ns in nodes if ns.command], n, f"the action of {n} nodes")
    if mapping.values == "observation":
        states = list(mapping.global_signals.values()) + [s for ns in nodes for s in (ns.position, ns.velocity) if s]
        check_width(segment, states, observation_size(n), f"an observation of {morphology.id} ({GLOBAL_DIM} + {NODE_DIM}×{n})")
