"""The records that make `store delete` all or nothing (docs/store.md, "Removing episodes").

A delete is planned whole, then written as `<root>/deletions/<id>.pending`: the batches it
removes, the files to move to the trash and the rewritten batch files it adds. The rewritten
files carry the delete's id in their footer and are not committed while its `.pending` record
is there. Renaming the record to `<id>.json` (a tombstone) commits the whole delete at once:
from then on readers ignore every batch it names, wherever its files are, and see the
rewritten files. Moving the removed files to the trash comes after and is finished by the next
delete or `store validate --fix` if a kill stops it; a `.pending` record that was never
committed is rolled back by them (its rewritten files removed, then the record renamed to
`<id>.rolledback`, which keeps any copy of them that is left uncommitted).

Tombstones stay after the trash is emptied, so that `store merge` does not bring a deleted
batch back (unless asked: `--include-deleted`, which takes the batch out of its tombstone).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sgmorph.errors import StoreError
from sgmorph.outputs import write_text_atomic
from sgmorph.store.files import file_sha256, fsync_dir, move_to

DELETIONS = "deletions"
"""Folder of the delete records (tombstones) under the store root."""
TRASH = "trash"
"""`store delete` moves removed files to <root>/trash/<their path in the store>."""
PENDING, COMMITTED, ROLLED_BACK = ".pending", ".json", ".rolledback"


@dataclass
class Deletions:
    """The delete records of a store, as the listing reads them."""

    batches: dict[str, Path]
    """Every batch a committed record removes, with its record."""
    pending: set[str]
    """Ids of deletes planned but not committed, or rolled back (their rewritten files are not
    committed: a reader that listed one before the rollback removed it must not take it for
    committed)."""


def read_deletions(root: Path) -> Deletions:
    """The delete records of the store at `root` (StoreError for one that cannot be read)."""
    folder = root / DELETIONS
    out = Deletions({}, set())
    if not folder.is_dir():
        return out
    for path in sorted(folder.iterdir()):
        if path.name.endswith(PENDING) or path.name.endswith(ROLLED_BACK):
            out.pending.add(path.name.rsplit(".", 1)[0])
        elif path.name.endswith(COMMITTED):
            for batch in read_record(path)["batches"]:
                out.batches[batch] = path
    out.pending -= {p.stem for p in out.batches.values()}
    return out


def read_record(path: Path) -> dict[str, Any]:
    """One delete record: {"where", "batches": {batch: {"episodes_sha256", "rewritten_as"}},
    "files": [paths in the store to move to the trash], "added": [paths of rewritten files],
    "discard": [paths of retired rewrites, to remove]} (paths relative to the store root)."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(record.get("batches"), dict) or not isinstance(record.get("files"), list):
            raise ValueError("batches or files missing")
        return record
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: not a readable delete record ({exc})") from None


def write_pending(root: Path, delete_id: str, record: dict[str, Any]) -> Path:
    """Write the plan of a delete before any of its files; return the record's path."""
    path = root / DELETIONS / f"{delete_id}{PENDING}"
    write_text_atomic(path, json.dumps(record, indent=1, sort_keys=True))
    fsync_dir(path.parent)
    return path


def commit(pending: Path) -> Path:
    """Commit a planned delete: one rename makes all of it visible to readers."""
    path = pending.with_name(pending.name[: -len(PENDING)] + COMMITTED)
    os.rename(pending, path)
    fsync_dir(path.parent)
    return path


def rewrite_record(path: Path, record: dict[str, Any]) -> None:
    """Replace a committed record (merge --include-deleted takes batches out of it), atomically."""
    write_text_atomic(path, json.dumps(record, indent=1, sort_keys=True))
    fsync_dir(path.parent)


def trash_path(root: Path, path: Path) -> Path:
    return root / TRASH / path.relative_to(root)


def trash_collision(root: Path, path: Path) -> str | None:
    """Why `path` cannot go to the trash (a file of other content has its name there), else None."""
    dest = trash_path(root, path)
    if os.path.lexists(dest) and (not dest.is_file() or file_sha256(dest) != file_sha256(path)):
        return f"{dest}: exists already with other content than {path}"
    return None


def to_trash(root: Path, path: Path) -> str:
    """Move `path` to the trash; a copy of the same bytes there already (a batch deleted, brought
    back and deleted again) is kept and `path` removed."""
    dest = trash_path(root, path)
    problem = trash_collision(root, path)
    if problem is not None:
        raise StoreError(problem)
    if os.path.lexists(dest):
        path.unlink()
        fsync_dir(path.parent)
    else:
        move_to(path, dest)
    return f"{path} -> {dest}"


def finish(root: Path) -> list[str]:
    """Finish what killed deletes left (hold the writers lock exclusively): the files of committed
    records still in the store go to the trash, planned deletes never committed are rolled back.
    Return the moves and removals made."""
    folder = root / DELETIONS
    done: list[str] = []
    if not folder.is_dir():
        return done
    for path in sorted(folder.iterdir()):
        if path.name.endswith(COMMITTED):
            record = read_record(path)
            for rel in record["files"]:
                if (root / rel).is_file():
                    done.append(to_trash(root, root / rel))
            for rel in record.get("discard", []):
                if (root / rel).is_file():
                    (root / rel).unlink()
                    done.append(f"removed {root / rel}")
        elif path.name.endswith(PENDING):
            for rel in read_record(path).get("added", []):
                if (root / rel).exists():
                    (root / rel).unlink()
                    done.append(f"removed {root / rel}")
            os.rename(path, path.with_name(path.name[: -len(PENDING)] + ROLLED_BACK))
            done.append(f"rolled back {path}")
    return done


def bring_back(root: Path, path: Path, batches: dict[str, list[Path]], retire: dict[str, list[Path]]) -> None:
    """Take `batches` (each with its files in the store, copied back already) out of the
    committed record at `path`, and put the rewrites in `retire` (a partly deleted batch brought
    back replaces the rewrite that kept the rest of it) in, their files to be removed (a copy
    of part of that batch; in the trash it would hide it): one atomic replace, so that readers
    see the batch or the rewrite, never both."""
    record = read_record(path)
    keep = {str(p.relative_to(root)) for files in batches.values() for p in files}
    for batch in batches:
        record["batches"].pop(batch, None)
    record["files"] = [rel for rel in record["files"] if rel not in keep]
    for batch, files in retire.items():
        record["batches"][batch] = {"episodes_sha256": file_sha256(files[0]), "rewritten_as": None, "retired": True}
        record["discard"] = record.get("discard", []) + [str(p.relative_to(root)) for p in files]
    rewrite_record(path, record)


def deleted_entry(path: Path, batch: str) -> dict[str, Any]:
    """What the record at `path` says of `batch`: "rewritten_as", the batch that holds the
    episodes the delete kept (None: removed whole); "retired": a rewrite that a batch brought
    back replaced (never brought back itself: it would hide that batch)."""
    return dict(read_record(path)["batches"].get(batch, {}))
