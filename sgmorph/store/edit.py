"""`store delete --where SQL` and `store empty-trash`: remove episodes from a store without
losing them by mistake (docs/store.md, "Removing episodes").

The episodes chosen by a WHERE clause over the `episodes` view leave the store in one of two
ways, each atomic for readers:

- a batch file all of whose episodes are chosen is moved, episodes file first (which
  uncommits the batch), then its steps file, to `<store>/trash/<its path in the store>`;
- a batch file with some episodes chosen is rewritten without them as a compacted pair of
  files that supersedes it (its steps file, then its episodes file, whose rename commits the
  replacement), after which the old pair is moved to the trash.

Nothing is deleted for good until `empty_trash`. The views, `validate` and training read only
the table folders, so they no longer see the removed episodes.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from sgmorph.errors import StoreError
from sgmorph.store.files import (
    FILE_RE,
    META_STEPS_SHA256,
    META_SUPERSEDES,
    file_name,
    file_sha256,
    move_to,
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

TRASH = "trash"
"""`store delete` moves removed files to <root>/trash/<their path in the store>."""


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


def _rewrite(part: Partition, i: int, keep: np.ndarray, dof: int) -> str:
    """Write the kept episodes of batch file i of `part` as a compacted pair that supersedes it."""
    meta = read_parquet(part.episodes[i]).cast(table_schema("episodes").arrow_schema())
    steps = read_parquet(part.steps[i]).cast(table_schema("steps").arrow_schema(dof))
    lengths = meta["num_steps"].to_numpy()
    meta, steps = meta.filter(pa.array(keep)), steps.filter(pa.array(np.repeat(keep, lengths)))
    gone = {part.batches[i]}
    if FILE_RE.match(part.episodes[i].name)["compacted"]:  # type: ignore[index]
        gone.update(supersedes(part.episodes[i]))
    name = file_name(new_batch_id(), table_schema("steps").major, compacted=True)
    steps_path = part.steps[i].parent / name
    write_parquet_atomic(steps_path, steps)
    write_parquet_atomic(part.episodes[i].parent / name, meta, {META_SUPERSEDES: json.dumps(sorted(gone)).encode(),
                                                               META_STEPS_SHA256: file_sha256(steps_path).encode()})
    return str(part.episodes[i].parent / name)


def _to_trash(root: Path, path: Path) -> str:
    dest = root / TRASH / path.relative_to(root)
    move_to(path, dest)
    return f"{path} -> {dest}"


def delete(store: Store, where: str, dry_run: bool = False) -> DeleteReport:
    """Remove the episodes `where` chooses, as the module docstring says (`dry_run`: list them and
    change nothing). The batch files it touches are checked first (DamagedFileError: run
    `store validate --fix`), so that no rewrite carries damage on. StoreError if there is no store."""
    store.check_exists()
    report = DeleteReport(where, dry_run, chosen_episodes(store, where))
    if dry_run or not report.episodes:
        return report
    chosen = {e["episode_id"] for e in report.episodes}
    with writers_lock(store.root, exclusive=True):  # no compaction or second delete in between
        listing = list_store(store.root)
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
                if not mask.all():
                    report.rewritten.append(_rewrite(part, i, ~mask, dof))
                elif FILE_RE.match(part.episodes[i].name)["compacted"]:  # type: ignore[index]
                    # files it superseded that a crash left behind would be seen again without it
                    replaced = set(supersedes(part.episodes[i]))
                    for path in listing.superseded:
                        m = FILE_RE.match(path.name)
                        if m and m["batch"] in replaced and path.parent in (part.episodes[i].parent, part.steps[i].parent):
                            report.moved.append(_to_trash(store.root, path))
                report.moved.append(_to_trash(store.root, part.episodes[i]))
                report.moved.append(_to_trash(store.root, part.steps[i]))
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
