"""The set of committed files of a store, listed consistently while writers run.

Rules (docs/store.md): a batch is committed when its episodes file exists; its steps
file was renamed into place before it. A batch named in the footer of a compacted
episodes file of the same partition is superseded. Everything else under a table folder
is a leftover of an interrupted write (ignored by readers) or an unknown file.
A batch named in a committed delete record (sgmorph.store.deletions) is deleted wherever its
files still are; a file rewritten by a delete that is still pending is not committed.
"""

from __future__ import annotations

import hashlib
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

from sgmorph.errors import StoreError
from sgmorph.store.deletions import read_deletions
from sgmorph.store.files import FILE_RE, META_DELETION, META_SUPERSEDES, footer, is_temporary, parse_partition
from sgmorph.store.schema import FLAT_TABLES, table_schema

MORPH_RE = re.compile(r"^m(?P<hash>[0-9a-f]{16})-v(?P<major>\d+)\.parquet$")
Key = tuple[str, str]


@dataclass
class Partition:
    """Committed files of one (family, morphology), batches in commit order."""

    family: str
    morphology: str
    batches: list[str] = field(default_factory=list)
    episodes: list[Path] = field(default_factory=list)
    steps: list[Path] = field(default_factory=list)
    morphology_files: list[Path] = field(default_factory=list)


@dataclass
class Listing:
    root: Path
    partitions: dict[Key, Partition]
    flat: dict[str, list[Path]]
    """Committed files of each of FLAT_TABLES."""
    leftovers: list[Path]
    superseded: list[Path]
    unknown: list[Path]
    missing_steps: list[Path]
    deleted: list[Path] = field(default_factory=list)
    """Files of batches a committed delete removed, not yet moved to the trash."""
    verified: set[Path] = field(default_factory=set)
    """Files whose page checksums a query has checked (catalog.verify_views)."""

    def files(self, table: str) -> list[Path]:
        """All committed files of a table, in a stable order."""
        if table in self.flat:
            return list(self.flat[table])
        attr = {"episodes": "episodes", "steps": "steps", "morphologies": "morphology_files"}[table]
        return [p for key in sorted(self.partitions) for p in getattr(self.partitions[key], attr)]

    @property
    def snapshot_id(self) -> str:
        # the episodes files name the committed batches (their steps and morphologies follow)
        names = sorted(str(p.relative_to(self.root)) for t in ("episodes", *FLAT_TABLES) for p in self.files(t))
        return "s" + hashlib.sha1("\n".join(names).encode()).hexdigest()[:16]


def _check_major(table: str, path: Path, major: str) -> None:
    known = table_schema(table).major
    if int(major) != known:
        raise StoreError(
            f"{path}: {table} schema version {major}.x; this sgmorph reads {known}.x — upgrade sgmorph"
        )


def _scan_partitioned(root: Path, table: str, leftovers: list[Path], unknown: list[Path]) -> dict[Key, dict[str, Path]]:
    """{(family, morphology): {batch: path}} of a table's partition folders, in batch order."""
    out: dict[Key, dict[str, Path]] = {}
    base = root / table
    if not base.is_dir():
        return out
    for fam_dir in sorted(base.iterdir()):
        if not fam_dir.is_dir():
            (leftovers if is_temporary(fam_dir) else unknown).append(fam_dir)
            continue
        for part_dir in sorted(fam_dir.iterdir()):
            key = parse_partition(part_dir) if part_dir.is_dir() else None
            if key is None:
                (leftovers if is_temporary(part_dir) else unknown).append(part_dir)
                continue
            files = out.setdefault(key, {})
            for path in sorted(part_dir.iterdir()):
                pattern = MORPH_RE if table == "morphologies" else FILE_RE
                m = pattern.match(path.name)
                if m:
                    _check_major(table, path, m["major"])
                    files[m["hash"] if table == "morphologies" else m["batch"]] = path
                elif is_temporary(path):
                    leftovers.append(path)
                else:
                    unknown.append(path)
    return out


def _scan_flat(root: Path, table: str, leftovers: list[Path], unknown: list[Path]) -> list[Path]:
    base = root / table
    if not base.is_dir():
        return []
    found = []
    for path in sorted(base.iterdir()):
        m = FILE_RE.match(path.name)
        if m:
            _check_major(table, path, m["major"])
            found.append(path)
        else:
            (leftovers if is_temporary(path) else unknown).append(path)
    return found


def _list_once(root: Path) -> Listing:
    leftovers: list[Path] = []
    unknown: list[Path] = []
    superseded: list[Path] = []
    missing: list[Path] = []
    # Episodes before steps: every episodes file seen has had its steps file renamed before it.
    episodes = _scan_partitioned(root, "episodes", leftovers, unknown)
    steps = _scan_partitioned(root, "steps", leftovers, unknown)
    morphs = _scan_partitioned(root, "morphologies", leftovers, unknown)
    deletions = read_deletions(root)
    deleted: list[Path] = []
    partitions: dict[Key, Partition] = {}
    for key in sorted(set(episodes) | set(steps) | set(morphs)):
        ep, st = episodes.get(key, {}), steps.get(key, {})
        gone: set[str] = set()
        uncommitted: set[str] = set()  # rewritten by a delete still pending
        for batch, path in ep.items():
            if FILE_RE.match(path.name)["compacted"] and batch not in deletions.batches:  # type: ignore[index]
                meta = footer(path)
                if meta.get(META_DELETION, b"").decode() in deletions.pending:
                    uncommitted.add(batch)
                else:
                    gone.update(json.loads(meta.get(META_SUPERSEDES, b"[]")))
        part = Partition(key[0], key[1], morphology_files=list(morphs.get(key, {}).values()))
        for batch, path in ep.items():
            if batch in uncommitted:
                leftovers.append(path)
            elif batch in deletions.batches:
                deleted.append(path)
            elif batch in gone:
                superseded.append(path)
            elif batch not in st:
                missing.append(path)
            else:
                part.batches.append(batch)
                part.episodes.append(path)
                part.steps.append(st[batch])
        for batch, path in st.items():
            if batch in deletions.batches:
                deleted.append(path)
            elif batch in gone:
                superseded.append(path)
            elif batch not in ep or batch in uncommitted:
                leftovers.append(path)  # steps of a batch whose episodes file never came (or is not committed)
        partitions[key] = part
    return Listing(
        root,
        partitions,
        {table: _scan_flat(root, table, leftovers, unknown) for table in FLAT_TABLES},
        leftovers,
        superseded,
        unknown,
        missing,
        deleted,
    )


def list_store(root: Path, attempts: int = 5) -> Listing:
    """A consistent listing. A compaction deleting the files it superseded between our two
    folder scans can make a batch look incomplete; such a listing is retried."""
    for _ in range(attempts - 1):
        try:
            listing = _list_once(root)
        except FileNotFoundError:
            time.sleep(0.01)
            continue
        if not listing.missing_steps:
            return listing
        time.sleep(0.01)
    return _list_once(root)
