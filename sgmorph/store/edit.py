"""`store delete --where SQL` and `store empty-trash`: remove episodes from a store without
losing them by mistake (docs/store.md, "Removing episodes").

A delete is all or nothing, for readers and after a kill (sgmorph.store.deletions). It plans
every step before making one: which batch files leave whole, which are rewritten without the
chosen episodes, where each removed file goes in `<store>/trash/<its path in the store>` (a
name taken there by other bytes refuses the delete, nothing written). Then:

1. the plan is written as a pending delete record;
2. each batch file with some episodes chosen is rewritten without them as a compacted pair
   that supersedes it, not committed while the record is pending;
3. the record is committed by one rename: every chosen batch is gone and every rewrite is
   there, at once;
4. the removed files (and the morphologies file of a morphology left without episodes, so
   that its family spec goes with them) are moved to the trash.

Nothing is deleted for good until `empty_trash`; the records stay, so that merging a store
that still holds a deleted batch does not bring it back.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from sgmorph.errors import StoreError
from sgmorph.store.deletions import TRASH, commit, finish, trash_collision, trash_path, to_trash, write_pending
from sgmorph.store.files import (
    FILE_RE,
    META_DELETION,
    META_STEPS_SHA256,
    META_SUPERSEDES,
    copy_file_atomic,
    file_name,
    file_sha256,
    new_batch_id,
    read_parquet,
    supersedes,
    verify_file,
    verify_steps,
    write_parquet_atomic,
    writers_lock,
)
from sgmorph.store.listing import Partition, list_store
from sgmorph.store.schema import table_schema
from sgmorph.store.store import Store


@dataclass
class DeleteReport:
    """What `store delete` chose and did (`dry_run`: chose only)."""

    where: str
    dry_run: bool
    episodes: list[dict[str, Any]] = field(default_factory=list)
    """One row per chosen episode: family, morphology, episode_id, design_id, policy, num_steps, return."""
    moved: list[str] = field(default_factory=list)
    rewritten: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return int(sum(e["num_steps"] for e in self.episodes))

    def as_dict(self) -> dict[str, Any]:
        return {"ok": True, **asdict(self), "steps": self.steps}


def chosen_episodes(store: Store, where: str) -> list[dict[str, Any]]:
    """The episodes a WHERE clause over the `episodes` view chooses (StoreError for bad SQL)."""
    if not where.strip():
        raise StoreError("store delete needs a WHERE clause (--where), e.g. \"policy = 'specialist'\"")
    try:
        return store.query(
            'SELECT family, morphology, episode_id, design_id, policy, num_steps, "return" FROM episodes '
            f"WHERE ({where}) ORDER BY family, morphology, episode_id"
        )
    except StoreError as exc:
        raise StoreError(f"store delete --where {where!r}: {exc}") from None


def _rewrite(part: Partition, i: int, keep: np.ndarray, dof: int, batch: str, delete_id: str) -> None:
    """Write the kept episodes of batch file i of `part` as the compacted pair `batch` that
    supersedes it, marked as a rewrite of delete `delete_id`."""
    meta = read_parquet(part.episodes[i]).cast(table_schema("episodes").arrow_schema())
    steps = read_parquet(part.steps[i]).cast(table_schema("steps").arrow_schema(dof))
    lengths = meta["num_steps"].to_numpy()
    meta, steps = meta.filter(pa.array(keep)), steps.filter(pa.array(np.repeat(keep, lengths)))
    gone = {part.batches[i]}
    if FILE_RE.match(part.episodes[i].name)["compacted"]:  # type: ignore[index]
        gone.update(supersedes(part.episodes[i]))
    steps_path, episodes_path = _rewritten(part, i, batch)
    write_parquet_atomic(steps_path, steps, {META_DELETION: delete_id.encode()})
    write_parquet_atomic(episodes_path, meta, {META_SUPERSEDES: json.dumps(sorted(gone)).encode(),
                                               META_STEPS_SHA256: file_sha256(steps_path).encode(),
                                               META_DELETION: delete_id.encode()})


def _rewritten(part: Partition, i: int, batch: str) -> tuple[Path, Path]:
    """(steps file, episodes file) of the rewrite `batch` of batch file i of `part`."""
    name = file_name(batch, table_schema("steps").major, compacted=True)
    return part.steps[i].parent / name, part.episodes[i].parent / name


@dataclass
class _Plan:
    """Every change of one delete, decided before the first is made."""

    batches: dict[str, dict[str, Any]] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    """Files to move to the trash, each batch's episodes file before its steps file."""
    rewrites: list[tuple[Partition, int, np.ndarray, int, str]] = field(default_factory=list)
    """(partition, batch file, episodes kept, dof, batch id of the rewrite)."""
    copies: list[Path] = field(default_factory=list)
    """Morphologies files copied into the trash, so that it reads as a store."""


def _plan(root: Path, chosen: set[str]) -> _Plan:
    """The plan of removing the episodes `chosen` (StoreError for a trash name taken by other
    bytes; DamagedFileError for a damaged batch file, so that no rewrite carries damage on)."""
    plan = _Plan()
    listing = list_store(root)
    for key in sorted(listing.partitions):
        part = listing.partitions[key]
        hits = []
        for i, path in enumerate(part.episodes):
            ids = read_parquet(path, ["episode_id"])["episode_id"].to_pylist()
            mask = np.array([e in chosen for e in ids], dtype=bool)
            if mask.any():
                hits.append((i, mask))
        if not hits:
            continue
        dof = int(read_parquet(part.morphology_files[0])["dof"][0].as_py())
        for i, mask in hits:
            verify_file(part.episodes[i])
            verify_steps(part.episodes[i], part.steps[i])
            rewrite = None if mask.all() else new_batch_id()
            plan.batches[part.batches[i]] = {"episodes_sha256": file_sha256(part.episodes[i]), "rewritten_as": rewrite}
            if rewrite is not None:
                plan.rewrites.append((part, i, ~mask, dof, rewrite))
            elif FILE_RE.match(part.episodes[i].name)["compacted"]:  # type: ignore[index]
                # files it superseded that a crash left behind would be seen again without it
                replaced = set(supersedes(part.episodes[i]))
                for path in listing.superseded:
                    m = FILE_RE.match(path.name)
                    if m and m["batch"] in replaced and path.parent in (part.episodes[i].parent, part.steps[i].parent):
                        plan.files.append(path)
            plan.files += [part.episodes[i], part.steps[i]]
        emptied = len(hits) == len(part.batches) and all(mask.all() for _, mask in hits)
        (plan.files if emptied else plan.copies).extend(part.morphology_files)
    problems = [p for p in (trash_collision(root, path) for path in plan.files) if p]
    if problems:
        raise StoreError(f"{problems[0]}; nothing was deleted (move that file out of the trash, or empty the trash)")
    return plan


def delete(store: Store, where: str, dry_run: bool = False) -> DeleteReport:
    """Remove the episodes `where` chooses, all or nothing, as the module docstring says
    (`dry_run`: list them and change nothing). StoreError, with nothing changed, if there is no
    store, a damaged batch file would be rewritten (run `store validate --fix`) or a trash name
    is taken by other bytes."""
    store.check_exists()
    report = DeleteReport(where, dry_run, chosen_episodes(store, where))
    if dry_run or not report.episodes:
        return report
    root = store.root
    with writers_lock(root, exclusive=True):  # no compaction or second delete in between
        finish(root)
        plan = _plan(root, {e["episode_id"] for e in report.episodes})
        delete_id = new_batch_id()
        added = [p for part, i, _, _, batch in plan.rewrites for p in reversed(_rewritten(part, i, batch))]
        pending = write_pending(root, delete_id, {
            "where": where, "created_at": time.time_ns(), "batches": plan.batches,
            "files": [str(p.relative_to(root)) for p in plan.files], "added": [str(p.relative_to(root)) for p in added]})
        for path in plan.copies:
            if not trash_path(root, path).exists():
                copy_file_atomic(path, trash_path(root, path))
        for part, i, keep, dof, batch in plan.rewrites:
            _rewrite(part, i, keep, dof, batch, delete_id)
            report.rewritten.append(str(_rewritten(part, i, batch)[1]))
        commit(pending)
        for path in plan.files:
            report.moved.append(to_trash(root, path))
    store.refresh()
    return report


def empty_trash(store: Store) -> list[str]:
    """Delete for good what `store delete` moved to the trash; return the files deleted."""
    store.check_exists()
    trash = store.root / TRASH
    if not trash.is_dir():
        return []
    files = sorted(str(p) for p in trash.rglob("*") if p.is_file())
    with writers_lock(store.root, exclusive=True):
        shutil.rmtree(trash)
    return files
