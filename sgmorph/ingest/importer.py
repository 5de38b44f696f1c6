"""`sgmorph import`: read a lab recording with its mapping, check everything, then write all
its episodes to the store in one atomic batch (or, with dry_run, only report them)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import h5py
import numpy as np

import sgmorph
from sgmorph.errors import ImportDataError
from sgmorph.ingest.assemble import EpisodeBuilder
from sgmorph.ingest.formats import FORMATS
from sgmorph.ingest.hdf5 import read_hdf5
from sgmorph.ingest.mapping import GLOBAL_FIELDS, Mapping, load_mapping
from sgmorph.ingest.recording import Segment, needs
from sgmorph.ingest.rosbag import read_rosbag
from sgmorph.ingest.tabular import read_csv, read_parquet
from sgmorph.ingest.validate import check_nodes, check_segment
from sgmorph.morphology import Morphology, find_family
from sgmorph.morphology.spec import is_family_path
from sgmorph.morphology.task import CONTROL_DT
from sgmorph.store import Episode, Store
from sgmorph.store.files import file_sha256

READERS: dict[str, Callable[..., list[Segment]]] = {
    "rosbag2": read_rosbag, "mcap": read_rosbag, "csv": read_csv, "parquet": read_parquet, "hdf5": read_hdf5,
}  # fmt: skip
SUFFIXES = {".db3": "rosbag2", ".mcap": "mcap", ".csv": "csv", ".parquet": "parquet", ".h5": "hdf5", ".hdf5": "hdf5"}
SIGNATURES = {"parquet": b"PAR1", "mcap": b"\x89MCAP0\r\n", "rosbag2": b"SQLite format 3\x00"}
"""The first bytes of each binary format (HDF5 is recognised by h5py: its signature may follow a user block)."""
NAMES = {"rosbag2": "a ROS 2 .db3 (SQLite)", "mcap": "an MCAP", "csv": "a text (CSV)", "parquet": "a Parquet", "hdf5": "an HDF5"}


@dataclass
class ImportReport:
    """What was (or, with dry_run, would be) imported."""

    path: str
    format: str
    family: str
    morphology: str
    design: list[float]
    episodes: int
    steps: int
    duration_s: float
    fields: dict[str, dict[str, float]]
    content_hash: str
    mapping_hash: str
    dry_run: bool
    episode_ids: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


def detect_format(path: Path) -> str:
    """The format of a file or folder from its name (a folder: a ROS 2 bag, or the files in it)."""
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            storage = next((SUFFIXES[p.suffix] for p in path.iterdir() if p.suffix in (".db3", ".mcap")), None)
            if storage:
                return storage
        kinds = {SUFFIXES[p.suffix.lower()] for p in path.iterdir() if p.suffix.lower() in SUFFIXES}
        if len(kinds) == 1:
            return kinds.pop()
        raise ImportDataError(f"{path}: cannot tell the format of this folder; give --format")
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise ImportDataError(f"{path}: unknown file type '{path.suffix}'; give --format ({', '.join(FORMATS)})")
    return fmt


def source_files(path: Path, fmt: str) -> list[Path]:
    """The files to read: a bag (folder or file), or each table/HDF5 file of a folder (one segment each)."""
    if not path.exists():
        raise ImportDataError(f"{path}: no such file or folder")
    if fmt in ("rosbag2", "mcap") or path.is_file():
        return [path]
    files = sorted(p for p in path.iterdir() if SUFFIXES.get(p.suffix.lower()) == fmt)
    if not files:
        raise ImportDataError(f"{path}: no {fmt} files in this folder")
    return files


def content_format(file: Path) -> str | None:
    """The format a file's first bytes show: a binary format's signature, else csv for text; None if unknown."""
    if h5py.is_hdf5(file):
        return "hdf5"
    with file.open("rb") as fh:
        head = fh.read(1024)
    found = next((fmt for fmt, magic in SIGNATURES.items() if head.startswith(magic)), None)
    return found or ("csv" if b"\0" not in head else None)


def check_content(path: Path, fmt: str) -> None:
    """A file (or the storage files of a bag folder) holds the format it is read as: a file's name or
    --format can be wrong, and rosbags would read a bag by its storage's suffix whatever the format."""
    files = [p for p in sorted(path.iterdir()) if p.suffix in (".db3", ".mcap")] if path.is_dir() else [path]
    for file in files:
        found = content_format(file)
        if found != fmt:
            what = f"but {NAMES[found]} file" if found else "(unknown binary content)"
            raise ImportDataError(f"{file}: not {NAMES[fmt]} file {what}; check --format")


def data_files(path: Path, fmt: str) -> list[Path]:
    """The files that hold a recording's data: a bag folder's storage files (not its
    metadata.yaml, which names them), else the files source_files reads."""
    if path.is_dir() and fmt in ("rosbag2", "mcap"):
        return sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    return source_files(path, fmt)


def content_hashes(path: Path, fmt: str) -> tuple[str, list[str]]:
    """(content hash, per-file hashes) of a recording, over the recorded data only: no file or
    folder name is part of them, so a renamed copy, or the .mcap/.db3 file of a bag folder
    imported before, hashes as the data it holds. One data file: its own hash (what
    `sha256sum` prints); several: the hash of their sorted hashes."""
    files = sorted("sha256:" + file_sha256(f) for f in data_files(path, fmt))
    if len(files) == 1:
        return files[0], files
    return "sha256:" + hashlib.sha256("\n".join(files).encode()).hexdigest(), files


def resolve_robot(mapping: Mapping, env: str | None, morphology_id: str | None,
                  design: Sequence[float] | str | None, store: Store | None = None) -> tuple[Morphology, np.ndarray]:
    """--env/--morphology/--design, else the mapping's `robot` defaults; a design is required.
    The family is found as every command finds it (find_family, with the store's families); a
    family file named by the mapping is relative to the mapping, as its message files are."""
    if not env and is_family_path(str(mapping.robot.get("env", ""))):
        env = str(mapping.path.parent / mapping.robot["env"])
    env = env or mapping.robot.get("env")
    morphology_id = morphology_id or mapping.robot.get("morphology")
    design = design if design is not None else mapping.robot.get("design")
    if not env or not morphology_id:
        raise ImportDataError(f"{mapping.path}: give --env and --morphology (or robot.env and robot.morphology in the mapping)")
    morphology = find_family(env, store).morphology(morphology_id)
    if design is None or isinstance(design, str):
        raise ImportDataError("give the recorded robot's --design (a lab robot has one design; 'random' is not allowed)")
    return morphology, morphology.validate_design(design)


def _stats(episodes: list[Episode], morphology: Morphology) -> dict[str, dict[str, float]]:
    def row(v: np.ndarray) -> dict[str, float]:
        return {"min": float(v.min()), "max": float(v.max()), "mean": float(v.mean())}

    g = np.concatenate([e.obs_global for e in episodes])
    n = np.concatenate([e.obs_nodes for e in episodes])
    a = np.concatenate([e.action for e in episodes])
    out = {f"global.{k}": row(g[:, i]) for i, k in enumerate(GLOBAL_FIELDS)}
    for j, node in enumerate(morphology.graph.nodes):
        out[f"{node}.position"] = row(n[:, j, 0])
        out[f"{node}.velocity"] = row(n[:, j, 1])
        out[f"{node}.action"] = row(a[:, j])
    out["reward"] = row(np.concatenate([e.reward for e in episodes]))
    return out


def read_episodes(path: Path, fmt: str, mapping: Mapping, morphology: Morphology) -> tuple[list[Episode], list[str]]:
    """Every episode of a recording, fully checked (ImportDataError on the first problem)."""
    check_nodes(mapping, morphology)
    rate = mapping.control_rate_hz or 1.0 / CONTROL_DT
    builder = EpisodeBuilder(mapping, morphology, rate)
    want = needs(mapping)
    episodes: list[Episode] = []
    skipped: list[str] = []
    for file in source_files(path, fmt):
        check_content(file, fmt)
        for segment in READERS[fmt](file, mapping, want):
            check_segment(segment, mapping, morphology)
            for k, rows in enumerate(builder.slices(segment)):
                episode, reason = builder.build(segment, rows, k, segment.start_ns)
                if episode is None:
                    skipped.append(reason or "")
                else:
                    episode.provenance["segment"] = segment.where
                    episode.provenance["episode_in_file"] = k
                    episodes.append(episode)
    if not episodes:
        raise ImportDataError(f"{path}: no episode with at least {mapping.min_steps} steps" + (f" ({skipped[0]})" if skipped else ""))
    return episodes, skipped


def already_imported(store: Store, files: Sequence[str]) -> int:
    """Number of stored episodes imported from a recording that shares a data file (by its hash)
    with one whose data files hash to `files`."""
    if not store.root.exists():
        return 0
    rows = store.query(
        "SELECT json_extract_string(provenance, '$.content_hash') AS content, "
        "json_extract(provenance, '$.file_hashes') AS files, count(*) AS n FROM episodes "
        "WHERE source = 'lab' GROUP BY ALL"
    )
    mine = set(files)
    return sum(int(r["n"]) for r in rows if r["content"] in mine or mine & set(json.loads(r["files"] or "[]")))


def import_recording(path: str | Path, mapping_path: str | Path, store: Store | None, fmt: str = "auto",
                     env: str | None = None, morphology_id: str | None = None,
                     design: Sequence[float] | str | None = None, dry_run: bool = False,
                     force: bool = False) -> ImportReport:
    """Import one recording (file or folder). Nothing is written unless every check passes."""
    path = Path(path)
    if not path.exists():
        raise ImportDataError(f"{path}: no such file or folder")
    mapping = load_mapping(mapping_path)
    fmt = detect_format(path) if fmt == "auto" else fmt
    if fmt not in READERS:
        raise ImportDataError(f"unknown format {fmt!r} (known: auto, {', '.join(FORMATS)})")
    morphology, x = resolve_robot(mapping, env, morphology_id, design, store)
    episodes, skipped = read_episodes(path, fmt, mapping, morphology)  # first, so a real mismatch is not hidden
    digest, files = content_hashes(path, fmt)
    if store is not None and not force and not dry_run:
        count = already_imported(store, files)
        if count:
            raise ImportDataError(f"{path}: already imported ({count} episodes with content hash {digest[:19]}…); use --force to import it again")
    now = datetime.now(timezone.utc).isoformat()
    for ep in episodes:
        ep.provenance.update({
            "importer": "sgmorph import", "source_path": str(path.resolve()), "format": fmt,
            "content_hash": digest, "file_hashes": files, "mapping_path": str(Path(mapping_path).resolve()), "mapping_hash": mapping.hash,
            "import_time": now, "sgmorph_version": sgmorph.__version__,
        })
    ids: list[str] = []
    if not dry_run:
        if store is None:
            raise ImportDataError("no store to import into")
        ids = store.write_episodes(morphology, x, episodes)
    steps = sum(len(e) for e in episodes)
    return ImportReport(
        path=str(path), format=fmt, family=morphology.family, morphology=morphology.id, design=[float(v) for v in x],
        episodes=len(episodes), steps=steps, duration_s=steps * (1.0 / (mapping.control_rate_hz or 1.0 / CONTROL_DT)),
        fields=_stats(episodes, morphology), content_hash=digest, mapping_hash=mapping.hash, dry_run=dry_run,
        episode_ids=ids, skipped=skipped,
    )
