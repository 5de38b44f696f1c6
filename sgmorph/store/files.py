"""Files of the store: names, atomic writes, locks, and the listing of committed files.

Layout (docs/store.md)::

    <root>/<table>/family=<F>/morphology=<M>/<batch>-v<major>.parquet   episodes, steps, morphologies
    <root>/<table>/<batch>-v<major>.parquet                               models, proposals

A file is written to `.tmp-<random>.partial` beside its final name, fsynced, renamed and
the folder fsynced. No glob or listing of committed files matches a temporary name. A
batch of episodes is two files with the same batch id: steps first, episodes last; a
batch is committed once its episodes file exists. Compacted files (`<batch>-c-v1`) carry
in their footer the list of batches they supersede.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import secrets
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterator

import pyarrow as pa
import pyarrow.parquet as pq

from sgmorph.errors import StoreError

COMPRESSION = "lz4"
ROW_GROUP_SIZE = 256 * 1024
META_SUPERSEDES = b"sgmorph.supersedes"
META_CHECKSUMS = b"sgmorph.page_checksums"
"""Footer key of files written with a CRC-32 on every page (files of older sgmorph versions have none)."""
META_STEPS_SHA256 = b"sgmorph.steps_sha256"
"""Footer key of an episodes file: the sha256 of its batch's steps file (written just before it)."""
META_DELETION = b"sgmorph.deletion"
"""Footer key of a file a delete rewrote: the delete's id (not committed while the delete is pending)."""
HINT = "check the store with `sgmorph store validate`"
TMP_PREFIX = ".tmp-"
TMP_SUFFIX = ".partial"
LOCK_NAME = ".writers.lock"
FILE_RE = re.compile(r"^(?P<batch>\d{19}-[0-9a-f]{8})(?P<compacted>-c)?-v(?P<major>\d+)\.parquet$")
KEY_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def new_batch_id() -> str:
    """Sortable, unique: nanoseconds since the epoch and 32 random bits."""
    return f"{time.time_ns():019d}-{secrets.token_hex(4)}"


def file_name(batch: str, major: int, compacted: bool = False) -> str:
    return f"{batch}{'-c' if compacted else ''}-v{major}.parquet"


def partition_dir(root: Path, table: str, family: str, morphology: str) -> Path:
    for what, key in (("family", family), ("morphology id", morphology)):
        if not KEY_RE.match(key):
            raise StoreError(f"{what} {key!r} cannot be stored: use letters, digits and _ . + -")
    return root / table / f"family={family}" / f"morphology={morphology}"


def parse_partition(folder: Path) -> tuple[str, str] | None:
    """(family, morphology) of a `family=F/morphology=M` folder, else None."""
    fam, morph = folder.parent.name, folder.name
    if fam.startswith("family=") and morph.startswith("morphology="):
        return fam[len("family=") :], morph[len("morphology=") :]
    return None


def is_temporary(path: Path) -> bool:
    return path.name.startswith(TMP_PREFIX) and path.name.endswith(TMP_SUFFIX)


def fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_parquet_atomic(path: Path, table: pa.Table, extra_metadata: dict[bytes, bytes] | None = None) -> None:
    """Write `table` to `path` so that `path` appears only complete: temp file, fsync, rename, fsync dir.

    Refuses to replace an existing file (files are immutable).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {META_CHECKSUMS: b"crc32", **(extra_metadata or {})}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **extra})
    tmp = path.with_name(f"{TMP_PREFIX}{secrets.token_hex(8)}-{path.name}{TMP_SUFFIX}")
    try:
        with open(tmp, "wb") as sink:
            pq.write_table(
                table,
                sink,
                compression=COMPRESSION,
                row_group_size=ROW_GROUP_SIZE,
                use_dictionary=[f.name for f in table.schema if pa.types.is_string(f.type)],
                write_statistics=True,
                write_page_checksum=True,  # every read verifies them (open_parquet)
            )
            sink.flush()
            os.fsync(sink.fileno())
        if path.exists():
            raise StoreError(f"{path}: already exists; store files are never replaced")
        os.rename(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)


def copy_file_atomic(src: Path, path: Path) -> None:
    """Copy `src` byte for byte to `path` as write_parquet_atomic writes: temporary file, fsync,
    rename, fsync of the folder, so that `path` appears only complete. Refuses to replace a file."""
    copy_files_atomic([(src, path)], workers=1)


def copy_files_atomic(pairs: list[tuple[Path, Path]], workers: int = 4) -> None:
    """copy_file_atomic of many (source, path) pairs: the bytes copied (in the kernel where it
    can: sendfile) and fsynced in parallel (a disk serves several flushes at once), then each
    file renamed into place (never over a file) and each folder fsynced once. A crash leaves temporary files, or some files in place."""
    if not pairs:
        return
    tmps = [path.with_name(f"{TMP_PREFIX}{secrets.token_hex(8)}-{path.name}{TMP_SUFFIX}") for _, path in pairs]

    def one(k: int) -> None:
        src, path = pairs[k]
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, tmps[k])
        with open(tmps[k], "rb") as f:
            os.fsync(f.fileno())

    try:
        with ThreadPoolExecutor(max(1, min(workers, len(pairs)))) as pool:
            list(pool.map(one, range(len(pairs))))
        for tmp, (_, path) in zip(tmps, pairs):
            if path.exists():
                raise StoreError(f"{path}: already exists; store files are never replaced")
            os.rename(tmp, path)
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
    for folder in sorted({path.parent for _, path in pairs}):
        fsync_dir(folder)


def move_to(path: Path, dest: Path) -> None:
    """Rename `path` to `dest` (same file system: the store's trash or quarantine), durably."""
    if os.path.lexists(dest):
        raise StoreError(f"{dest}: exists already; cannot move {path} there")
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.rename(path, dest)
    fsync_dir(dest.parent)
    fsync_dir(path.parent)


@contextlib.contextmanager
def writers_lock(root: Path, exclusive: bool) -> Iterator[None]:
    """Shared while writing (writers never wait on each other); exclusive to clean up leftovers,
    so that the temporary files of a live writer are never taken for a crash's leftovers."""
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def compact_lock(root: Path) -> Iterator[None]:
    """One compaction at a time (two could supersede the same batches twice)."""
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / ".compact.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(f"{root}: another compaction is running") from None
        yield
    finally:
        os.close(fd)


class DamagedFileError(StoreError):
    """A committed file that cannot be read as Parquet, or whose pages fail their checksums.
    Readers stop rather than serve a store with data missing or changed; `store validate`
    lists it as a problem (`problem`) and `validate --fix` moves its batch aside."""

    def __init__(self, path: Path, reason: str, what: str = "not a readable Parquet file") -> None:
        self.path, self.reason, self.what = path, reason, what
        super().__init__(f"{path}: {what}; {HINT}")

    @property
    def problem(self) -> str:
        return f"{self.path}: {self.what}" + (f" ({self.reason})" if self.reason else "")


@contextlib.contextmanager
def reading(path: Path) -> Iterator[None]:
    """Turn pyarrow's errors on a damaged `path` into DamagedFileError. A file that is gone
    (FileNotFoundError: a compaction removed it after the listing) is not damage and passes."""
    try:
        yield
    except FileNotFoundError:
        raise
    except (OSError, pa.ArrowException) as exc:
        # "Could not open Parquet input source '<path>': Parquet magic bytes not found in footer. Either ..."
        reason = first_line(exc).split("': ", 1)[-1].split(". ")[0].rstrip(".")
        if "checksum" in reason.lower():
            raise DamagedFileError(path, reason, "damaged: a page checksum does not match its data") from None
        raise DamagedFileError(path, reason) from None


def open_parquet(path: Path) -> pq.ParquetFile:
    """`path` opened for reading with page checksum verification (close it after use).

    DamagedFileError for a folder in a file's place or a footer that cannot be read."""
    if path.is_dir():  # pyarrow would read a folder as an (empty) dataset
        raise DamagedFileError(path, "", "a folder, not a Parquet file")
    with reading(path):
        return pq.ParquetFile(path, page_checksum_verification=True)


def read_parquet(path: Path, columns: list[str] | None = None) -> pa.Table:
    """`columns` (default: all) of a store file, every page read checked against its checksum."""
    with open_parquet(path) as pf, reading(path):
        return pf.read(columns=columns)


def verify_file(path: Path) -> None:
    """Read every page of `path`, one row group at a time, checking its checksum (DamagedFileError)."""
    with open_parquet(path) as pf, reading(path):
        for i in range(pf.num_row_groups):
            pf.read_row_group(i)


def file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes, hex (what `sha256sum` prints), read 1 MiB at a time."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def recorded_steps_sha256(episodes: Path) -> str | None:
    """The sha256 of its steps file that an episodes file records (None: written before hashes)."""
    with open_parquet(episodes) as pf:
        value = (pf.schema_arrow.metadata or {}).get(META_STEPS_SHA256)
    return value.decode() if value else None


def steps_hash_error(steps: Path) -> DamagedFileError:
    return DamagedFileError(steps, "", "damaged: its sha256 differs from the one its episodes file recorded")


def verify_steps(episodes: Path, steps: Path) -> None:
    """Check a committed steps file, footer included, against the sha256 its episodes file
    recorded (a whole-file hash is cheaper than reading every page); a batch written
    before hashes by its page checksums. DamagedFileError otherwise, with pyarrow's words where
    pyarrow sees the damage."""
    recorded = recorded_steps_sha256(episodes)
    if recorded is None or steps.is_dir() or file_sha256(steps) != recorded:
        verify_file(steps)
        if recorded is not None:
            raise steps_hash_error(steps)


def first_line(exc: Exception) -> str:
    """An error's first line for a one-line message (a damaged file's bytes can be in it)."""
    lines = "".join(c for c in str(exc) if c.isprintable() or c == "\n").strip().splitlines()
    return lines[0].strip() if lines else type(exc).__name__


def footer(path: Path) -> dict[bytes, bytes]:
    """The key-value metadata of a store file's Parquet footer."""
    with open_parquet(path) as pf:
        return dict(pf.schema_arrow.metadata or {})


def supersedes(path: Path) -> list[str]:
    """Batches a compacted file replaces (read from its footer)."""
    return json.loads(footer(path).get(META_SUPERSEDES, b"[]"))
