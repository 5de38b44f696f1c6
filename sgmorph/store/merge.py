"""`store merge SRC... --store DST`: the committed experience and registered models of other
stores (other runs, machines, collaborators) copied into one (docs/store.md, "Merging stores").

Order of work, so that a refusal writes nothing and a kill at any point leaves DST readable
with nothing half-visible:

1. every source and DST is listed and every one of its committed files checked: steps files
   against the sha256 their episodes files recorded, the other files by their page checksums,
   and every registered checkpoint against the hashes recorded when it was registered;
2. every body (family/morphology id) and every graph of every family spec is compared with
   DST's and with the other sources' under the same id (sgmorph.store.specs): a conflict is
   refused with the message of a write;
3. the files are copied byte for byte under their own names (batch ids are unique; the
   episodes files into a DST whose settings say private provenance are rewritten with it),
   each as a store write is made (temporary file, fsync, rename): a morphology's file first,
   then per batch its steps file and last its episodes file, which commits the batch; a
   checkpoint's folder before the models file that registers it.

What DST holds already is skipped: a file of the same name and the same content, or a batch
that a compaction of DST has merged into another file. Merging twice therefore changes
nothing, and a merge killed midway completes when it is run again. A batch DST deleted stays
out unless `include_deleted` (sgmorph.store.deletions).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import pyarrow as pa

from sgmorph.errors import StoreError
from sgmorph.store.checkpoints import check_checkpoint, checkpoint_sha256
from sgmorph.store.deletions import bring_back, deleted_entry, read_deletions
from sgmorph.store.files import (FILE_RE, copy_file_atomic, copy_files_atomic, file_sha256, fsync_dir, read_parquet,
                                 supersedes, verify_file, verify_steps, write_parquet_atomic, writers_lock)
from sgmorph.store.listing import Key, Listing, Partition, list_store
from sgmorph.store.provenance import private
from sgmorph.store.schema import FLAT_TABLES
from sgmorph.store.settings import read_settings
from sgmorph.store.specs import listing_source, spec_problems
from sgmorph.store.store import Store


@dataclass
class MergeReport:
    """What a merge copied and what it found DST held already."""

    sources: list[str] = field(default_factory=list)
    batches: int = 0
    episodes: int = 0
    steps: int = 0
    morphologies: int = 0
    models: int = 0
    proposals: int = 0
    skipped_batches: int = 0
    skipped_models: int = 0
    skipped_proposals: int = 0
    skipped_deleted: int = 0
    """Batches DST deleted (its delete records name them), left out unless include_deleted."""
    restored: int = 0
    """Batches DST deleted that include_deleted brought back."""

    def as_dict(self) -> dict[str, Any]:
        return {"ok": True, **asdict(self)}


def _verify(store: Store) -> Listing:
    """The listing of a source store, every committed file and checkpoint checked (StoreError)."""
    store.check_exists()
    listing = list_store(store.root)
    if listing.missing_steps:
        raise StoreError(f"{listing.missing_steps[0]}: committed episodes file without its steps file; "
                         f"check the store with `sgmorph store validate --store {store.root}`")
    for part in listing.partitions.values():
        if part.batches and len(part.morphology_files) != 1:
            raise StoreError(f"{store.root}: {part.family}/{part.morphology}: expected one morphologies file, "
                             f"found {len(part.morphology_files)}")
        for path in part.morphology_files:
            verify_file(path)
        for episodes, steps in zip(part.episodes, part.steps):
            verify_file(episodes)
            verify_steps(episodes, steps)
    for table in FLAT_TABLES:
        for path in listing.files(table):
            verify_file(path)
    for path in listing.files("models"):
        for row in read_parquet(path, ["model_id", "path", "extra"]).to_pylist():
            problems, _ = check_checkpoint(store.root, row)
            if problems:
                raise StoreError(problems[0])
    return listing


def _check_bodies(dst: Listing, sources: list[Listing]) -> None:
    """StoreError (the message of a refused write) if two stores, or a store and a built-in
    family, vouch for different bodies under one id: their morphologies and every graph of
    the family specs they carry (sgmorph.store.specs)."""
    problems = spec_problems([listing_source(dst), *(listing_source(s) for s in sources)])
    if problems:
        raise StoreError(problems[0])


def _same(a: Path, b: Path) -> bool:
    return file_sha256(a) == file_sha256(b)


def _private_episodes(path: Path) -> pa.Table:
    """An episodes file's table with each row's provenance as a private store keeps it (its
    footer, with the sha256 of its steps file, unchanged: the steps are copied as they are)."""
    table = read_parquet(path)
    column = table.schema.get_field_index("provenance")
    kept = [json.dumps(private(json.loads(p)), sort_keys=True, default=str) if p else p
            for p in table["provenance"].to_pylist()]
    return table.set_column(column, table.schema.field(column), pa.array(kept, table.schema.field(column).type))


def _copy_episodes(src: Path, dest: Path, private_provenance: bool) -> None:
    """Copy a batch's episodes file into DST byte for byte, or rewritten with private provenance."""
    if private_provenance:
        write_parquet_atomic(dest, _private_episodes(src))
    else:
        copy_file_atomic(src, dest)


def _same_batch(src: Path, dest: Path, private_provenance: bool) -> bool:
    """Whether DST's episodes file `dest` is the source's `src` as _copy_episodes copies it."""
    if not private_provenance:
        return _same(src, dest)
    return _private_episodes(src).equals(read_parquet(dest)) or _same(src, dest)


def _copy_once(src: Path, dest: Path) -> bool:
    """Copy `src` to `dest` unless `dest` holds the same bytes (False: it did). StoreError if
    `dest` exists with other bytes (two stores cannot both have written one batch)."""
    if dest.exists():
        if not _same(src, dest):
            raise StoreError(f"{dest}: exists with other content than {src}; the stores cannot be merged")
        return False
    copy_file_atomic(src, dest)
    return True


def _copy_checkpoint(src: Path, dest: Path) -> None:
    """A checkpoint folder (or file) copied whole: into a temporary folder, fsynced, renamed."""
    if dest.exists():
        if checkpoint_sha256(src) != checkpoint_sha256(dest):
            raise StoreError(f"{dest}: a checkpoint of this name exists with other content than {src}")
        return
    if src.is_file():
        copy_file_atomic(src, dest)
        return
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.parent / f".tmp-{dest.name}-{secrets.token_hex(4)}"
    tmp.mkdir()
    try:
        for path in sorted(src.iterdir()):
            if path.is_file():
                shutil.copyfile(path, tmp / path.name)
                with open(tmp / path.name, "rb") as f:
                    os.fsync(f.fileno())
        os.rename(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    fsync_dir(dest.parent)


def _held_batches(listing: Listing) -> dict[Key, set[str]]:
    """Per partition of DST: its committed batches and those its compacted files replaced."""
    held: dict[Key, set[str]] = {}
    for key, part in listing.partitions.items():
        batches = set(part.batches)
        for path in part.episodes:
            if FILE_RE.match(path.name)["compacted"]:  # type: ignore[index]
                batches.update(supersedes(path))
        held[key] = batches
    return held


@dataclass
class _Dst:
    """What merge reads of DST before copying into it."""

    store: Store
    listing: Listing
    held: dict[Key, set[str]]
    deleted: dict[str, Path]
    include_deleted: bool
    private: bool
    """DST's settings say provenance "private": the episodes files copied in keep only that much."""


def _restorable(dst: _Dst, key: Key, batch: str) -> dict[str, list[Path]] | None:
    """If `include_deleted` brings back the deleted `batch` (one removed whole, or one partly
    removed whose rewrite is still a live batch of DST): the rewrite it retires, with its
    episodes and steps files ({} for none). Else None."""
    if not dst.include_deleted:
        return None
    entry = deleted_entry(dst.deleted[batch], batch)
    rewrite = entry.get("rewritten_as")
    if entry.get("retired"):
        return None
    if rewrite is None:
        return {}
    part = dst.listing.partitions.get(key)
    if part is None or rewrite not in part.batches:
        return None  # the rest of it was deleted or compacted since
    i = part.batches.index(rewrite)
    return {rewrite: [part.episodes[i], part.steps[i]]}


def _merge_source(listing: Listing, dst: _Dst, report: MergeReport) -> None:
    root = dst.store.root
    for key in sorted(listing.partitions):
        part = listing.partitions[key]
        if not part.batches:
            continue
        rel = part.episodes[0].parent.relative_to(listing.root / "episodes")
        morph_dir = root / "morphologies" / rel
        if not (morph_dir.is_dir() and any(morph_dir.glob("m*-v*.parquet"))):
            copy_file_atomic(part.morphology_files[0], morph_dir / part.morphology_files[0].name)
            report.morphologies += 1
        mine = dst.held.setdefault(key, set())
        todo: list[tuple[str, Path, Path, Path]] = []
        restore: dict[str, dict[str, list[Path]]] = {}
        for batch, episodes, steps in zip(part.batches, part.episodes, part.steps):
            dest = root / "episodes" / rel / episodes.name
            compacted = FILE_RE.match(episodes.name)["compacted"]  # type: ignore[index]
            replaced = set(supersedes(episodes)) if compacted else set()
            if batch in dst.deleted:
                back = _restorable(dst, key, batch)
                if back is None:
                    report.skipped_deleted += 1
                else:
                    restore[batch] = back
                    if not dest.exists():
                        todo.append((batch, episodes, steps, dest))
            elif replaced & set(dst.deleted):  # a source's compaction of a batch DST deleted: it stays out
                report.skipped_deleted += 1
            elif dest.exists():  # its footer records its steps file's sha256: equal bytes, same batch
                if not _same_batch(episodes, dest, dst.private):
                    raise StoreError(f"{dest}: exists with other content than {episodes}; the stores cannot be merged")
                report.skipped_batches += 1
            elif batch in mine:  # merged before, then compacted in DST
                report.skipped_batches += 1
            elif replaced & mine:
                raise StoreError(f"{episodes}: this compacted file holds batches the store {root} holds already "
                                 f"({sorted(replaced & mine)[0]}); merge the store before compacting it")
            else:
                todo.append((batch, episodes, steps, dest))
            mine.update({batch, *replaced})
        steps_pairs = []
        for _, _, steps, _ in todo:  # a steps file is there already after a killed merge
            target = root / "steps" / rel / steps.name
            if target.exists():
                if not _same(steps, target):
                    raise StoreError(f"{target}: exists with other content than {steps}; the stores cannot be merged")
            else:
                steps_pairs.append((steps, target))
        copy_files_atomic(steps_pairs)  # every steps file first, in parallel: none is committed yet
        for batch, episodes, _, dest in todo:
            _copy_episodes(episodes, dest, dst.private)  # commits the batch (a deleted one: once out of its record)
            if batch not in restore:
                _count(report, episodes)
        _bring_back(dst, part, rel, restore, report)
    for table, counted, skipped in (("models", "models", "skipped_models"),
                                    ("proposals", "proposals", "skipped_proposals")):
        for path in listing.files(table):
            if table == "models":
                for row in read_parquet(path, ["path"]).to_pylist():
                    rel_path = Path(str(row["path"]))
                    if not rel_path.is_absolute():
                        _copy_checkpoint(listing.root / rel_path, root / rel_path)
            copied = _copy_once(path, root / table / path.name)
            setattr(report, counted if copied else skipped, getattr(report, counted if copied else skipped) + 1)


def _count(report: MergeReport, episodes: Path) -> None:
    table = read_parquet(episodes, ["num_steps"])
    report.batches += 1
    report.episodes += table.num_rows
    report.steps += int(sum(table["num_steps"].to_pylist()))


def _bring_back(dst: _Dst, part: Partition, rel: Path, restore: dict[str, dict[str, list[Path]]],
                report: MergeReport) -> None:
    """Take the deleted batches `restore` of one source partition (their files copied back
    already) out of DST's delete records, each record in one atomic replace, with the
    morphologies file they need and the rewrites they retire."""
    root = dst.store.root
    names = dict(zip(part.batches, (p.name for p in part.episodes)))
    morphs = sorted((root / "morphologies" / rel).glob("m*-v*.parquet"))
    by_record: dict[Path, list[str]] = {}
    for batch in restore:
        by_record.setdefault(dst.deleted.pop(batch), []).append(batch)
    for record, batches in by_record.items():
        files = {b: [root / "episodes" / rel / names[b], root / "steps" / rel / names[b], *morphs] for b in batches}
        bring_back(root, record, files, {r: f for b in batches for r, f in restore[b].items()})
        for batch in batches:
            _count(report, root / "episodes" / rel / names[batch])
            report.restored += 1


def merge(sources: Sequence[Store | str | Path], dst: Store, include_deleted: bool = False) -> MergeReport:
    """Copy the committed batches and registered models (with their checkpoints) of `sources`
    into `dst`, as the module docstring says; StoreError (nothing written) for a damaged source
    file, a checkpoint that fails its hash, or a body that conflicts with DST's or another
    source's under the same id."""
    stores = [s if isinstance(s, Store) else Store(s) for s in sources]
    if not stores:
        raise StoreError("store merge needs at least one source store")
    for store in stores:
        if store.root.resolve() == dst.root.resolve():
            raise StoreError(f"{store.root}: is the destination store; a store cannot be merged into itself")
    listings = [_verify(store) for store in stores]
    dst_listing = _verify(dst) if dst.root.exists() else list_store(dst.root)  # a damaged DST is refused too
    _check_bodies(dst_listing, listings)
    report = MergeReport(sources=[str(s.root) for s in stores])
    target = _Dst(dst, dst_listing, _held_batches(dst_listing), dict(read_deletions(dst.root).batches), include_deleted,
                  read_settings(dst.root)["provenance"] == "private")
    with writers_lock(dst.root, exclusive=False):
        for listing in listings:
            _merge_source(listing, target, report)
    dst.refresh()
    return report
