"""Vectorised decoding of chosen fields from many CDR-serialised ROS 2 messages at once.

A 1-hour recording holds millions of small messages of one type. Decoding them one by
one (`Typestore.deserialize_cdr`) costs ~10 µs each in Python; here the messages of one
topic are concatenated into one byte buffer and every field is located for all messages
together with numpy (one gather per field). Sequences must have the same length in every
message and a wanted string sequence (JointState.name) the same contents; otherwise
`NonUniformLayout` is raised and the caller decodes message by message
(`decode_fields_slow`), which gives the same result.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde.utils import SIZEMAP, align

DTYPES = {
    "bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "<i2", "uint16": "<u2",
    "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}  # fmt: skip


CHUNK = 1 << 16
"""Messages per gather when their layouts differ (bounds the index array's memory)."""


class NonUniformLayout(Exception):
    """The messages do not share one layout (different sequence lengths or names)."""


class CorruptMessage(Exception):
    """A message is shorter than its own layout says (a truncated or corrupt recording)."""


class _Walk:
    """Positions (absolute byte offsets into the joined buffer) of every message, moved
    field by field through the message definition."""

    def __init__(self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, typestore: Any) -> None:
        self.buf, self.ends, self.typestore = buf, ends, typestore
        self.base = starts + 4  # CDR alignment is relative to the end of the encapsulation header
        self.pos = self.base.copy()
        self.out: dict[str, Any] = {}
        lengths = ends - starts
        self.fixed_length = int(lengths[0]) if len(lengths) and np.all(lengths == lengths[0]) else 0

    def align(self, size: int, where: np.ndarray | None = None) -> None:
        if size <= 1:
            return
        rel = self.pos - self.base
        aligned = self.base + (rel + size - 1) // size * size
        self.pos = aligned if where is None else np.where(where, aligned, self.pos)

    def _check(self, nbytes: np.ndarray | int) -> None:
        if np.any(self.pos + nbytes > self.ends):
            raise CorruptMessage(int(np.argmax(self.pos + nbytes > self.ends)))

    def gather(self, dtype: str, count: int) -> np.ndarray:
        """`count` values of `dtype` at every message's position: a strided view when all
        messages have one length and the field one offset, else a gather in chunks."""
        size = np.dtype(dtype).itemsize
        nbytes = size * count
        self._check(nbytes)
        n = len(self.pos)
        rel = self.pos - (self.base - 4)
        if self.fixed_length and np.all(rel == rel[0]):
            rows = self.buf[: n * self.fixed_length].reshape(n, self.fixed_length)
            values = np.ascontiguousarray(rows[:, rel[0] : rel[0] + nbytes]).view(dtype)
        else:
            values = np.empty((n, count), dtype=dtype)
            for lo in range(0, n, CHUNK):
                idx = self.pos[lo : lo + CHUNK, None] + np.arange(nbytes)
                values[lo : lo + CHUNK] = self.buf[idx].view(dtype).reshape(-1, count)
        return values if count != 1 else values[:, 0]

    def uint32(self) -> np.ndarray:
        self.align(4)
        value = self.gather("<u4", 1).astype(np.int64)
        self.pos = self.pos + 4
        return value

    def string(self, wanted: bool) -> bytes | None:
        length = self.uint32()
        self._check(length)
        first = None
        if wanted:
            if np.any(length != length[0]):
                raise NonUniformLayout
            region = self.gather("u1", int(length[0])).reshape(len(self.pos), -1)
            if np.any(region != region[0]):
                raise NonUniformLayout
            first = region[0].tobytes()
        self.pos = self.pos + length
        return first

    def message(self, msgtype: str, prefix: str, wanted: set[str]) -> None:
        for name, desc in self.typestore.fielddefs[msgtype][1]:
            path = f"{prefix}{name}"
            if not any(w == path or w.startswith(path + ".") for w in wanted):
                self.skip_or_read(desc, path, set(), store=False)
            else:
                self.skip_or_read(desc, path, wanted, store=True)

    def skip_or_read(self, desc: Any, path: str, wanted: set[str], store: bool) -> None:
        kind, info = desc
        self.align(align(desc, self.typestore))
        if kind == Nodetype.NAME:
            self.message(info, path + ".", wanted)
        elif kind == Nodetype.BASE:
            if info[0] == "string":
                self.string(False)
            else:
                if store:
                    self.out[path] = self.gather(DTYPES[info[0]], 1)
                self.pos = self.pos + SIZEMAP[info[0]]
        else:
            sub, count = info
            if kind == Nodetype.SEQUENCE:
                counts = self.uint32()
                if store and np.any(counts != counts[0]):
                    raise NonUniformLayout
                count = int(counts[0])
                if np.any(counts != count):  # skipped field of varying length
                    self._skip_varying(sub, counts)
                    return
            self._elements(sub, count, path, wanted, store)

    def _skip_varying(self, sub: Any, counts: np.ndarray) -> None:
        if sub[0] == Nodetype.BASE and sub[1][0] != "string":
            size = SIZEMAP[sub[1][0]]
            self.align(size, counts > 0)
            self._check(counts * size)
            self.pos = self.pos + counts * size
            return
        raise NonUniformLayout

    def _elements(self, sub: Any, count: int, path: str, wanted: set[str], store: bool) -> None:
        kind, info = sub
        if kind == Nodetype.BASE and info[0] != "string":
            if count:
                self.align(SIZEMAP[info[0]])
                if store:
                    self.out[path] = self.gather(DTYPES[info[0]], count).reshape(len(self.pos), count)
                self.pos = self.pos + count * SIZEMAP[info[0]]
            elif store:
                self.out[path] = np.zeros((len(self.pos), 0))
        elif kind == Nodetype.BASE:
            names = [self.string(store) for _ in range(count)]
            if store:
                self.out[path] = tuple(n[:-1].decode() for n in names if n is not None)
        else:
            for i in range(count):
                self.align(align(sub, self.typestore))
                self.message(info, f"{path}.{i}.", wanted if store else set())


def decode_fields(typestore: Any, msgtype: str, raws: Sequence[bytes], paths: set[str]) -> dict[str, Any]:
    """Decode `paths` (dotted field names, e.g. 'angular_velocity.y', 'position', 'name')
    from every message: numeric fields give arrays [n] (scalars) or [n, k] (arrays,
    sequences), string sequences a tuple of str. Raises NonUniformLayout or CorruptMessage."""
    lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
    ends = np.cumsum(lengths)
    starts = ends - lengths
    buf = np.frombuffer(b"".join(raws), dtype=np.uint8)
    if np.any(lengths < 4):
        raise CorruptMessage(int(np.argmax(lengths < 4)))
    if np.any(buf[starts + 1] != 1):  # encapsulation 0x0001 = CDR little-endian
        raise NonUniformLayout
    walk = _Walk(buf, starts, ends, typestore)
    walk.message(msgtype, "", paths)
    missing = paths - set(walk.out)
    if missing:
        raise KeyError(", ".join(sorted(missing)))
    return walk.out


def decode_fields_slow(typestore: Any, msgtype: str, raws: Sequence[bytes], paths: set[str]) -> list[dict[str, Any]]:
    """Reference decoder: one `deserialize_cdr` per message; per message, path -> value
    (numbers, numpy arrays, or a list of str for string sequences)."""
    rows = []
    for raw in raws:
        msg = typestore.deserialize_cdr(raw, msgtype)
        row = {}
        for path in paths:
            value = msg
            for part in path.split("."):
                value = value[int(part)] if part.isdigit() else getattr(value, part)
            row[path] = value
        rows.append(row)
    return rows
