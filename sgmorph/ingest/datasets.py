"""`sgmorph export-episodes`: a store's episodes as a dataset other tools read, a Minari
dataset or a LeRobot dataset (docs/importing.md, "Exporting episodes").

A dataset holds one robot (G, ξ) at one control period, as both formats have one observation
and action space and one frame rate: `--where` must choose the episodes of one family,
morphology and design. Each dataset folder also gets `sgmorph.mapping.yaml` and `family.json`,
with which `sgmorph import` reads the dataset back into a store as the same transitions.
The folder is written beside its final place and renamed into it when complete.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

from sgmorph.errors import SgmorphError, StoreError
from sgmorph.ingest.dataset_formats import write_lerobot, write_minari
from sgmorph.morphology import Morphology, find_family
from sgmorph.morphology.task import CONTROL_DT, GLOBAL_DIM, NODE_DIM
from sgmorph.outputs import OutputError, new_file
from sgmorph.store import Episode

if TYPE_CHECKING:
    from sgmorph.store import Store

DATASET_FORMATS = ("minari", "lerobot")
MAPPING_FILE = "sgmorph.mapping.yaml"
FAMILY_FILE = "family.json"
MINARI_NAME = re.compile(r"^[-_\w]+-v\d+$")
"""A Minari dataset id without a namespace, NAME-vN: the name a Minari dataset folder must have."""


class DatasetExportError(SgmorphError):
    """Episodes cannot be exported as asked (none chosen, several robots, a bad folder name)."""


def chosen_robot(store: Store, where: str) -> tuple[list[dict[str, Any]], float]:
    """The episodes `where` (SQL over the `episodes` view) chooses, oldest first, and their
    control period; DatasetExportError unless they are of one robot at one control period.
    Episodes stored before control periods were recorded have the simulator's, CONTROL_DT."""
    store.check_exists()
    try:
        rows = store.query(
            "SELECT episode_id, family, morphology, design_id, design, "
            f"coalesce(json_extract(provenance, '$.control_dt')::DOUBLE, {CONTROL_DT}) AS control_dt "
            f"FROM episodes WHERE ({where}) ORDER BY created_at, episode_id")
    except StoreError as exc:
        raise DatasetExportError(f"export-episodes --where {where!r}: {exc}") from None
    if not rows:
        raise DatasetExportError(f"export-episodes --where {where!r}: no episode of {store.root} matches")
    robots = sorted({(r["family"], r["morphology"], r["design_id"]) for r in rows})
    if len(robots) > 1:
        shown = ", ".join(f"{f}/{m} {d}" for f, m, d in robots[:3]) + (", …" if len(robots) > 3 else "")
        raise DatasetExportError(
            f"export-episodes --where {where!r} chooses episodes of {len(robots)} robots ({shown}); a dataset holds "
            f"one robot: add e.g. \"AND morphology = '{robots[0][1]}' AND design_id = '{robots[0][2]}'\"")
    periods = sorted({float(r["control_dt"]) for r in rows})
    if len(periods) > 1:
        raise DatasetExportError(f"export-episodes --where {where!r} chooses episodes at control periods "
                                 f"{', '.join(f'{p:g}' for p in periods)} s; a dataset has one frame rate")
    return rows, periods[0]


def stored_episodes(store: Store, ids: list[str], dof: int) -> Iterator[Episode]:
    """The episodes `ids` with every step, read from the store's steps files, in that order."""
    quoted = ", ".join("'" + i.replace("'", "''") + "'" for i in ids)
    table = store.query_table(f"SELECT * FROM steps WHERE episode_id IN ({quoted}) ORDER BY episode_id, frame_index")
    owner = table.column("episode_id").to_numpy(zero_copy_only=False)

    def matrix(name: str, width: int) -> np.ndarray:
        return table.column(name).combine_chunks().flatten().to_numpy().reshape(-1, width)

    g, n, a = matrix("observation.global", GLOBAL_DIM), matrix("observation.nodes", NODE_DIM * dof), matrix("action", dof)
    g2, n2 = matrix("next.observation.global", GLOBAL_DIM), matrix("next.observation.nodes", NODE_DIM * dof)
    reward = table.column("reward").to_numpy()
    terminated = table.column("terminated").to_numpy(zero_copy_only=False)
    truncated = table.column("truncated").to_numpy(zero_copy_only=False)
    for episode_id in ids:
        rows = np.flatnonzero(owner == episode_id)
        yield Episode(g[rows], n[rows].reshape(-1, dof, NODE_DIM), a[rows], reward[rows], g2[rows],
                      n2[rows].reshape(-1, dof, NODE_DIM), terminated[rows], truncated[rows])


def dataset_folder(path: str | Path, fmt: str, force: bool = False) -> Path:
    """`path` if a dataset folder of `fmt` may be made there (outputs.new_file: an existing
    parent folder we write in, no folder there unless `force`); a Minari folder is named NAME-vN."""
    if fmt not in DATASET_FORMATS:
        raise DatasetExportError(f"format {fmt!r}: episodes are exported as {' or '.join(DATASET_FORMATS)}")
    target = Path(path)
    if fmt == "minari" and not MINARI_NAME.match(target.name):
        raise OutputError(f"{target}: a Minari dataset's folder is named by its id, NAME-vN (e.g. {target.name}-v0)")
    return new_file(target, force, is_folder=True)


def mapping_text(fmt: str, morphology: Morphology, design: list[float], control_dt: float) -> str:
    """The mapping with which `sgmorph import` reads the dataset back (docs/importing.md): the
    observation vector's elements by index, values already in observation units."""
    where = ("the Minari dataset's data/main_data.hdf5" if fmt == "minari" else "the LeRobot dataset's data/ Parquet files")
    obs, act = ("observations", "actions") if fmt == "minari" else ("observation.state", "action")
    lines = [f"# Mapping for {where} (written by sgmorph export-episodes).", "mapping_version: 1",
             f"robot: {{env: {FAMILY_FILE}, morphology: {morphology.id}, design: {json.dumps(design)}}}",
             "values: observation", f"control_rate_hz: {1.0 / control_dt!r}",
             "episodes: {split: file}" if fmt == "minari" else "episodes: {split: column, field: episode_index}",
             "global:"]
    names = ("height", "x_velocity", "pitch", "pitch_velocity", "z_velocity")
    lines += [f"  {name}: {{field: {obs}, index: {k}}}" for k, name in enumerate(names)]
    lines += ["joints:", "  nodes:"]
    for j, node in enumerate(morphology.graph.nodes):
        q, qd = GLOBAL_DIM + NODE_DIM * j, GLOBAL_DIM + NODE_DIM * j + 1
        lines.append(f"    {node}: {{position: {{field: {obs}, index: {q}}}, velocity: {{field: {obs}, index: {qd}}}}}")
    lines += ["action:", "  nodes:"]
    lines += [f"    {node}: {{command: {{field: {act}, index: {j}}}}}" for j, node in enumerate(morphology.graph.nodes)]
    lines += ["reward: {field: rewards}" if fmt == "minari" else "reward: {field: next.reward}",
              "terminated: {field: terminations}" if fmt == "minari" else "terminated: {field: next.terminated}"]
    return "\n".join(lines) + "\n"


def _fsync_tree(folder: Path) -> None:
    for path in sorted(folder.rglob("*"), reverse=True):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _move_into_place(tmp: Path, target: Path) -> None:
    """Rename the complete folder `tmp` to `target`, replacing the folder there (`--force`)."""
    old = target.with_name(f".{target.name}.{secrets.token_hex(4)}.old")
    if target.exists():
        os.replace(target, old)
    os.replace(tmp, target)
    shutil.rmtree(old, ignore_errors=True)


def export_episodes(store: Store, fmt: str, path: str | Path, where: str = "true", force: bool = False) -> dict[str, Any]:
    """Write the episodes `where` chooses (one robot, see chosen_robot) as a `fmt` dataset in
    the folder `path`, with the mapping and family file that import it back; return what was
    written. Nothing is left at `path` or beside it if anything fails."""
    target = dataset_folder(path, fmt, force)
    rows, control_dt = chosen_robot(store, where)
    first = rows[0]
    morphology = find_family(first["family"], store).morphology(first["morphology"])
    design = [float(v) for v in first["design"]]
    episodes = list(stored_episodes(store, [r["episode_id"] for r in rows], morphology.dof))
    # an absolute path: Minari's storage joins a relative one to itself
    tmp = target.absolute().with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
    try:
        tmp.mkdir()
        meta = {"family": morphology.family, "morphology": morphology.id, "design": design,
                "episode_ids": [r["episode_id"] for r in rows], "control_dt": control_dt}
        if fmt == "minari":
            write_minari(tmp, target.name, morphology, episodes, meta)
        else:
            write_lerobot(tmp, morphology, episodes, meta)
        (tmp / MAPPING_FILE).write_text(mapping_text(fmt, morphology, design, control_dt), encoding="utf-8")
        (tmp / FAMILY_FILE).write_text(json.dumps(morphology.family_spec, indent=2) + "\n", encoding="utf-8")
        _fsync_tree(tmp)
        _move_into_place(tmp, target)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write the dataset ({exc.strerror or exc})") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return {"path": str(target), "format": fmt, "family": morphology.family, "morphology": morphology.id,
            "design": design, "episodes": len(episodes), "steps": int(sum(len(e) for e in episodes)),
            "control_dt": control_dt, "fps": 1.0 / control_dt, "mapping": str(target / MAPPING_FILE)}
