"""`store validate` and `store compact`: check every file against its schema, its page
checksums and the episodes metadata, and every registered checkpoint against its recorded
hash; move damaged committed batches aside (quarantine); merge small batch files atomically;
remove leftovers of interrupted writes."""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sgmorph.errors import SgmorphError, StoreError
from sgmorph.morphology.resolve import body_difference
from sgmorph.morphology.spec import Family, load_family, load_family_file, search_path
from sgmorph.store.checkpoints import check_checkpoint
from sgmorph.store.files import (
    FILE_RE,
    META_CHECKSUMS,
    META_STEPS_SHA256,
    META_SUPERSEDES,
    DamagedFileError,
    compact_lock,
    file_name,
    file_sha256,
    move_to,
    new_batch_id,
    open_parquet,
    read_parquet,
    steps_hash_error,
    supersedes,
    verify_file,
    verify_steps,
    write_parquet_atomic,
    writers_lock,
)
from sgmorph.store.deletions import DELETIONS, PENDING, finish, read_deletions, to_trash
from sgmorph.store.listing import Listing, Partition, list_store
from sgmorph.store.schema import FLAT_TABLES, check_table, table_schema
from sgmorph.store.specs import Source, morphology_rows, spec_problems
from sgmorph.store.store import Store

COMPACT_TARGET_ROWS = 2_000_000
"""compact merges consecutive batches of a morphology until a file holds about this many steps."""
QUARANTINE = "quarantine"
"""`validate --fix` moves a damaged committed batch to <root>/quarantine/<its path in the store>."""


@dataclass
class Report:
    """What validate or compact found and did; `ok` is False when there are problems."""

    problems: list[str] = field(default_factory=list)
    leftovers: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    merged: list[str] = field(default_factory=list)
    quarantined: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    damaged: list[list[str]] = field(default_factory=list)
    """Committed batches with a damaged file: [episodes file, steps file] or [models/proposals file]."""
    unchecked: int = 0
    """Files written without page checksums (older sgmorph): damage inside them goes unseen."""
    files: int = 0
    episodes: int = 0
    steps: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, object]:
        return {"ok": self.ok, **self.__dict__}


def _read_reporting(path: Path, report: Report, batch: list[Path] | None) -> pa.Table | None:
    """The table, or None with the damage listed as a problem (validate goes on) and the files
    of its `batch` recorded for `--fix` to move aside (None: a morphologies file, which stays)."""
    try:
        table = read_parquet(path)
    except DamagedFileError as exc:
        report.problems.append(exc.problem)
        if batch is not None and [str(p) for p in batch] not in report.damaged:
            report.damaged.append([str(p) for p in batch])
        return None
    if (table.schema.metadata or {}).get(META_CHECKSUMS) is None:
        report.unchecked += 1
    return table


def _check_partition(part: Partition, report: Report, seen_ids: set[str]) -> None:
    where = f"{part.family}/{part.morphology}"
    if part.batches and len(part.morphology_files) != 1:
        report.problems.append(f"{where}: expected one morphologies file, found {len(part.morphology_files)}")
        return
    if not part.morphology_files:
        return
    mpath = part.morphology_files[0]
    mtable = _read_reporting(mpath, report, None)
    report.files += 1
    if mtable is None:
        return
    report.problems += check_table("morphologies", mtable.schema, str(mpath))
    dof, dim = int(mtable["dof"][0].as_py()), len(mtable["design_names"][0].as_py())
    for batch, epath, spath in zip(part.batches, part.episodes, part.steps):
        report.files += 2
        meta = _read_reporting(epath, report, [epath, spath])
        if meta is None:
            continue
        steps = _read_reporting(spath, report, [epath, spath])
        if steps is None:
            continue
        bad = check_table("episodes", meta.schema, str(epath)) + check_table("steps", steps.schema, str(spath), dof)
        report.problems += bad
        if bad:
            continue
        recorded = (meta.schema.metadata or {}).get(META_STEPS_SHA256)
        if recorded and file_sha256(spath) != recorded.decode():  # readable, but not as written
            report.problems.append(steps_hash_error(spath).problem)
            report.damaged.append([str(epath), str(spath)])
            continue
        ids = meta["episode_id"].to_pylist()
        dupes = seen_ids.intersection(ids) | {i for i, n in Counter(ids).items() if n > 1}
        if dupes:
            report.problems.append(f"{epath}: column 'episode_id': duplicate ids {sorted(dupes)[:3]}")
        seen_ids.update(ids)
        if not FILE_RE.match(epath.name)["compacted"] and set(meta["batch"].to_pylist()) != {batch}:  # type: ignore[index]
            report.problems.append(f"{epath}: column 'batch' does not match the file's batch {batch}")
        lengths = meta["num_steps"].to_numpy()
        for col, want in (("design", dim), ("start.observation.global", 5), ("start.observation.nodes", 2 * dof)):
            widths = pc.list_value_length(meta[col]).to_numpy()
            if not np.all(widths == want):
                report.problems.append(f"{epath}: column {col!r}: expected {want} values per row")
        bad_source = set(meta["source"].to_pylist()) - {"sim", "lab"}
        if bad_source:
            report.problems.append(f"{epath}: column 'source': unknown values {sorted(bad_source)}")
        if int(lengths.sum()) != steps.num_rows:
            report.problems.append(
                f"{spath}: {steps.num_rows} rows but column 'num_steps' of {epath.name} sums to {int(lengths.sum())}"
            )
            continue
        owner = steps["episode_id"].combine_chunks().dictionary_encode()  # dictionary in order of appearance
        if owner.dictionary.to_pylist() != ids or not np.array_equal(
            owner.indices.to_numpy(), np.repeat(np.arange(len(ids)), lengths)
        ):
            report.problems.append(f"{spath}: column 'episode_id' does not follow the episodes of {epath.name}")
        expect_frame = np.concatenate([np.arange(n) for n in lengths]) if len(lengths) else np.zeros(0)
        if not np.array_equal(steps["frame_index"].to_numpy(), expect_frame):
            report.problems.append(f"{spath}: column 'frame_index' is not 0, 1, ... within each episode")
        report.episodes += meta.num_rows
        report.steps += steps.num_rows


def _remove_leftovers(store: Store, report: Report) -> None:
    """Delete leftovers (finishing or rolling back what killed deletes left, sgmorph.store.deletions)
    and move morphologies files no committed episode uses to the trash (a family spec that
    nothing was collected with), holding the writers lock exclusively so no live writer's
    files go."""
    with writers_lock(store.root, exclusive=True):
        report.removed += finish(store.root)
        listing = list_store(store.root)
        for path in listing.superseded + listing.leftovers:
            path.unlink(missing_ok=True)
            report.removed.append(str(path))
        for part in listing.partitions.values():
            if not part.batches:
                report.removed += [to_trash(store.root, path) for path in part.morphology_files]
    store.refresh()


def _families(listing: Listing, env: str | None) -> dict[str, Family]:
    """The family spec each stored family is read with: `env`'s (a name or a family file) for
    its family, else the one found by name (built-in or on $SGMORPH_FAMILY_PATH), if any."""
    families: dict[str, Family] = {}
    if env is not None:
        family = load_family(env)
        families[family.name] = family
    for name in sorted({key[0] for key in listing.partitions} - set(families)):
        path = search_path(name)
        if path is not None:
            families[name] = load_family_file(path)
    return families


def _check_bodies(listing: Listing, report: Report, env: str | None) -> None:
    """A problem for each stored morphology whose body differs from the one the family spec it
    is read with gives under its id (its episodes were simulated with another body)."""
    try:
        families = _families(listing, env)
    except SgmorphError as exc:
        report.problems.append(str(exc))
        return
    for key in sorted(listing.partitions):
        part, family = listing.partitions[key], families.get(key[0])
        mine = next((m for m in family.morphologies if m.id == key[1]), None) if family else None
        if mine is None or len(part.morphology_files) != 1:
            continue
        try:
            row = read_parquet(part.morphology_files[0]).to_pylist()[0]
        except DamagedFileError:
            continue  # listed as damage already
        difference = body_difference({**row, "morphology": key[1]}, mine)
        if difference is not None:
            name, stored, given = difference
            report.problems.append(
                f"{part.morphology_files[0]}: the episodes of {key[0]}/{key[1]} were stored with {name} "
                f"{json.dumps(stored)}, but the family spec {family.source} gives {json.dumps(given)}: "  # type: ignore[union-attr]
                "read with that spec they describe another body")


def _check(store: Store, env: str | None = None) -> Report:
    """What validate finds, changing nothing."""
    report = Report()
    try:
        listing = list_store(store.root)
    except DamagedFileError as exc:  # a compacted episodes file whose footer cannot be read
        report.problems.append(exc.problem)
        report.damaged.append([str(exc.path), str(store.root / "steps" / exc.path.relative_to(store.root / "episodes"))])
        return report
    except StoreError as exc:
        report.problems.append(str(exc))
        return report
    report.problems += [f"{p}: not a file of the store (unknown name)" for p in listing.unknown]
    report.problems += [f"{p}: committed episodes file without its steps file" for p in listing.missing_steps]
    seen: set[str] = set()
    for key in sorted(listing.partitions):
        _check_partition(listing.partitions[key], report, seen)
    for table in FLAT_TABLES:
        for path in listing.files(table):
            report.files += 1
            t = _read_reporting(path, report, [path])
            if t is None:
                continue
            bad = check_table(table, t.schema, str(path))
            report.problems += bad
            if table == "models" and not bad:
                for row in t.select(["model_id", "path", "extra"]).to_pylist():
                    problems, notes = check_checkpoint(store.root, row)
                    report.problems += problems
                    report.notes += notes
    if report.unchecked:
        report.notes.append(f"{report.unchecked} files were written without page checksums (by an older sgmorph): "
                            "damage inside them cannot be detected")
    _check_bodies(listing, report, env)
    report.problems += spec_problems([Source(str(path), f"the morphologies file {path}", [row])
                                      for path, row in morphology_rows(listing)])
    report.leftovers = [str(p) for p in listing.leftovers + listing.superseded + listing.deleted]
    report.leftovers += [str(store.root / DELETIONS / f"{i}{PENDING}") for i in sorted(read_deletions(store.root).pending)]
    return report


def _quarantine(store: Store, report: Report) -> None:
    """Move the files of each damaged committed batch to <root>/quarantine/<same path>, the
    episodes file first (so the batch is uncommitted before its steps file goes)."""
    with writers_lock(store.root, exclusive=True):
        for batch in report.damaged:
            for name in batch:
                path = Path(name)
                if not os.path.lexists(path):
                    continue
                dest = store.root / QUARANTINE / path.relative_to(store.root)
                move_to(path, dest)
                report.quarantined.append(f"{path} -> {dest}")
    store.refresh()


def validate(store: Store, fix: bool = False, strict: bool = False, env: str | None = None) -> Report:
    """Check every committed file against its schema, its page checksums and the episodes
    metadata, and every registered checkpoint against the hash recorded at registration.

    Leftovers of interrupted writes (temporary files, steps of uncommitted batches, files a
    compaction superseded) are ignored by readers and listed, not counted as problems unless
    `strict` (then they are listed as problems only); `fix` removes them. `fix` also moves
    each damaged committed batch (its episodes and steps files, or a models/proposals file)
    to <root>/quarantine/, keeping its path, and checks the store again. StoreError if there
    is no store at the root.

    Each stored body is also compared with the family spec it is read with (`env`, a family
    name or file, for its family; the others by name, where sgmorph finds one): a stored
    morphology whose body differs from that spec's under its id is a problem.
    """
    store.check_exists()
    if env is not None:
        load_family(env)  # a bad --env is bad input, not a problem of the store
    report = _check(store, env)
    if fix and report.damaged:
        quarantined: list[str] = []
        for _ in range(10):  # a quarantined compacted file can reveal the batches it superseded
            _quarantine(store, report)
            quarantined += report.quarantined
            report = _check(store, env)
            if not report.damaged:
                break
        report.quarantined = quarantined
    if fix:
        _remove_leftovers(store, report)
        report.leftovers = []
    if strict:  # each leftover is reported once: as a problem
        report.problems += [f"{p}: leftover of an interrupted write" for p in report.leftovers]
        report.leftovers = []
    return report


def _merge(part: Partition, group: list[int], dof: int) -> str:
    """Write the batches at positions `group` (verified by compact before) as one compacted pair
    of files; return its batch."""
    e_schema, s_schema = table_schema("episodes").arrow_schema(), table_schema("steps").arrow_schema(dof)
    meta = pa.concat_tables([read_parquet(part.episodes[i]).cast(e_schema) for i in group])
    steps = pa.concat_tables([read_parquet(part.steps[i]).cast(s_schema) for i in group])
    gone = set()
    for i in group:
        gone.add(part.batches[i])
        if FILE_RE.match(part.episodes[i].name)["compacted"]:  # type: ignore[index]
            gone.update(supersedes(part.episodes[i]))
    batch = new_batch_id()
    name = file_name(batch, table_schema("steps").major, compacted=True)
    steps_path = part.steps[0].parent / name
    write_parquet_atomic(steps_path, steps)
    write_parquet_atomic(part.episodes[0].parent / name, meta, {META_SUPERSEDES: json.dumps(sorted(gone)).encode(),
                                                                META_STEPS_SHA256: file_sha256(steps_path).encode()})
    for i in group:  # superseded now; readers already ignore them
        part.episodes[i].unlink(missing_ok=True)
        part.steps[i].unlink(missing_ok=True)
    return batch


def compact(store: Store, target_rows: int = COMPACT_TARGET_ROWS) -> Report:
    """Merge consecutive small batch files of each morphology into files of about `target_rows`
    steps (each merge commits like a write), then remove leftovers. A damaged committed file
    anywhere in the store (page checksums or recorded sha256 failing) stops it before it writes
    anything (DamagedFileError: `store validate --fix` quarantines it), so that no merge
    carries damage into a new file and none hides it. StoreError if there is no store at the root."""
    store.check_exists()  # before the locks, which would create the folder
    report = Report()
    with compact_lock(store.root):
        listing = list_store(store.root)
        for part in listing.partitions.values():
            for episodes, steps in zip(part.episodes, part.steps):
                verify_file(episodes)
                verify_steps(episodes, steps)
        for key in sorted(listing.partitions):
            part = listing.partitions[key]
            if len(part.batches) < 2:
                continue
            dof = int(read_parquet(part.morphology_files[0])["dof"][0].as_py())
            rows = []
            for path in part.steps:
                with open_parquet(path) as pf:
                    rows.append(pf.metadata.num_rows)
            groups: list[list[int]] = [[]]
            total = 0
            for i, n in enumerate(rows):
                if groups[-1] and total + n > target_rows:
                    groups.append([])
                    total = 0
                groups[-1].append(i)
                total += n
            for group in (g for g in groups if len(g) > 1):
                with writers_lock(store.root, exclusive=False):
                    batch = _merge(part, group, dof)
                report.merged.append(f"{key[0]}/{key[1]}: {len(group)} batches -> {batch}")
                report.files += len(group)
        _remove_leftovers(store, report)
    return report
