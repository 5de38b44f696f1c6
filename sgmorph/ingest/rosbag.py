"""Reader for ROS 2 bags (a bag folder, or a single .db3 or .mcap file) with `rosbags`.

Messages of each needed topic are decoded together (`cdr.decode_fields`); JointState-like
arrays keep their joint names so that joints are matched by name, never by position.
"""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from sgmorph.errors import ImportDataError
from sgmorph.ingest.cdr import CorruptMessage, NonUniformLayout, decode_fields, decode_fields_slow
from sgmorph.ingest.mapping import Mapping
from sgmorph.ingest.recording import Need, Segment, Stream

READ_ERRORS = (ReaderError, OSError, sqlite3.DatabaseError, ValueError, struct.error, EOFError, KeyError, IndexError)
"""What rosbags raises on a truncated or corrupt bag."""


def typestore_for(mapping: Mapping) -> Any:
    """The ROS 2 Humble typestore plus the mapping's custom message types (.msg files)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, file in mapping.types:
        try:
            store.register(get_types_from_msg(Path(file).read_text(), name))
        except OSError as exc:
            raise ImportDataError(f"{mapping.path}: types: cannot read {file}: {exc.strerror}") from None
        except Exception as exc:  # rosbags' msg parser raises its own TypesysError and parse errors
            raise ImportDataError(f"{mapping.path}: types: {file}: not a valid .msg definition for {name}: {exc}") from None
    return store


def read_rosbag(path: Path, mapping: Mapping, needs: dict[str, Need]) -> list[Segment]:
    """Read the needed topics of one bag into one segment."""
    typestore = typestore_for(mapping)
    raws: dict[str, list[bytes]] = {t: [] for t in needs}
    stamps: dict[str, list[int]] = {t: [] for t in needs}
    try:
        with Reader(path) as reader:
            present = {c.topic: c for c in reader.connections}
            for topic in needs:
                if topic not in present:
                    raise ImportDataError(
                        f"{path}: no topic '{topic}' in the bag (topics: {', '.join(sorted(present)) or 'none'})"
                    )
                msgtype = present[topic].msgtype
                if msgtype not in typestore.fielddefs:
                    raise ImportDataError(
                        f"{path}: topic '{topic}' has message type {msgtype}, unknown to sgmorph; "
                        "register it from its .msg file under 'types' in the mapping"
                    )
            conns = [c for c in reader.connections if c.topic in needs]
            for conn, stamp, raw in reader.messages(conns):
                raws[conn.topic].append(raw)
                stamps[conn.topic].append(stamp)
    except READ_ERRORS as exc:
        raise ImportDataError(f"{path}: cannot read the bag (truncated or corrupt?): {exc}") from None
    streams = {}
    for topic, need in needs.items():
        if not raws[topic]:
            raise ImportDataError(f"{path}: topic '{topic}' has no messages")
        streams[topic] = _decode_topic(path, topic, present[topic].msgtype, typestore, raws[topic], stamps[topic], need, mapping)
    return [Segment(str(path), streams)]


def _decode_topic(
    path: Path, topic: str, msgtype: str, typestore: Any, raws: list[bytes], stamps: list[int], need: Need, mapping: Mapping
) -> Stream:
    wanted = _expand(typestore, msgtype, set(need.fields))
    if need.by_name:
        wanted.add("name")
    use_header = mapping.time_source == "header" and "header" in dict(typestore.fielddefs[msgtype][1])
    if use_header:
        wanted |= {"header.stamp.sec", "header.stamp.nanosec"}
    try:
        try:
            cols = decode_fields(typestore, msgtype, raws, wanted)
        except NonUniformLayout:
            cols = _stack(decode_fields_slow(typestore, msgtype, raws, wanted), wanted, need, f"{path}: topic '{topic}'")
    except ImportDataError:
        raise
    except CorruptMessage as exc:
        raise ImportDataError(f"{path}: topic '{topic}': message {exc.args[0]} is truncated or corrupt") from None
    except KeyError as exc:
        raise ImportDataError(f"{path}: topic '{topic}' ({msgtype}) has no field {exc.args[0]}") from None
    except Exception as exc:  # rosbags' deserializer raises SerdeError, struct.error and others
        raise ImportDataError(f"{path}: topic '{topic}': cannot decode a message (truncated or corrupt?): {exc}") from None
    if use_header:
        time_ns = cols.pop("header.stamp.sec").astype(np.int64) * 1_000_000_000 + cols.pop("header.stamp.nanosec")
    else:
        time_ns = np.asarray(stamps, dtype=np.int64)
    names = cols.pop("name", None)
    fields: dict[str, np.ndarray] = {}
    for f in need.fields:
        parts = [p for p in cols if p.startswith(f + ".")]
        fields[f] = np.stack([cols[p] for p in parts], axis=1).astype(np.float64) if parts else np.asarray(cols[f], dtype=np.float64)
    stream = Stream(topic, time_ns, fields)
    for f in need.by_name:
        if names is None or fields[f].ndim != 2 or fields[f].shape[1] != len(names):
            width = fields[f].shape[1] if fields[f].ndim == 2 else 1
            raise ImportDataError(
                f"{path}: topic '{topic}': field '{f}' has {width} values but {0 if names is None else len(names)} joint names"
            )
        stream.names[f] = tuple(names)
    return stream


def _expand(typestore: Any, msgtype: str, paths: set[str]) -> set[str]:
    """Replace a path naming a nested message (e.g. 'orientation') by its numeric leaves in
    definition order (orientation.x, .y, .z, .w)."""
    out = set()
    for path in paths:
        current: str | None = msgtype
        for part in path.split("."):
            desc = dict(typestore.fielddefs[current][1]).get(part) if current else None
            current = desc[1] if desc is not None and desc[0] == Nodetype.NAME else None
        if current is not None:
            out |= {f"{path}.{leaf}" for leaf, _ in typestore.fielddefs[current][1]}
        else:
            out.add(path)
    return out


def _stack(rows: list[dict[str, Any]], wanted: set[str], need: Need, where: str) -> dict[str, Any]:
    """Per-message values -> columns; name-indexed arrays are aligned on the union of names
    (NaN where a message lacks a joint, which validation then reports)."""
    if "name" not in wanted:
        return {p: np.array([r[p] for r in rows], dtype=np.float64) for p in wanted}
    order: dict[str, int] = {}
    for r in rows:
        for n in r["name"]:
            order.setdefault(n, len(order))
    cols: dict[str, Any] = {"name": tuple(order)}
    for p in wanted - {"name"}:
        if p in need.by_name:
            out = np.full((len(rows), len(order)), np.nan)
            for i, r in enumerate(rows):
                values = np.asarray(r[p], dtype=np.float64)
                if values.size != len(r["name"]):
                    raise ImportDataError(f"{where}: message {i}: field '{p}' has {values.size} values but {len(r['name'])} joint names")
                out[i, [order[n] for n in r["name"]]] = values
            cols[p] = out
        else:
            cols[p] = np.array([r[p] for r in rows], dtype=np.float64)
    return cols
