"""Fast loading for training: steps of one morphology as torch tensors, and start states.

Path: Parquet (pyarrow, multithreaded) → Arrow buffers → numpy views → torch.from_numpy,
with no Python loop over rows. Filters are applied to the (small) episodes table first;
steps files whose episodes are all filtered out are not read.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import torch

from sgmorph.errors import StoreError
from sgmorph.nn.device import to_device
from sgmorph.store.episode import GLOBAL_DIM, NODE_DIM
from sgmorph.store.files import open_parquet, reading
from sgmorph.store.listing import Partition
from sgmorph.store.provenance import DEFAULT_PURPOSE
from sgmorph.store.schema import check_version

class NothingMatches(StoreError):
    """The filters of a load leave no episode of the morphology (all evaluation ones, say)."""


STEP_COLUMNS = (
    "observation.global",
    "observation.nodes",
    "action",
    "reward",
    "next.observation.global",
    "next.observation.nodes",
    "terminated",
    "truncated",
)


@dataclass
class Transitions:
    """M transitions of one morphology (N nodes, design dimension D) as torch tensors."""

    obs_global: torch.Tensor  # [M, 5] float32
    obs_nodes: torch.Tensor  # [M, N, 2]
    action: torch.Tensor  # [M, N]
    reward: torch.Tensor  # [M]
    next_obs_global: torch.Tensor  # [M, 5]
    next_obs_nodes: torch.Tensor  # [M, N, 2]
    terminated: torch.Tensor  # [M] bool
    truncated: torch.Tensor  # [M] bool
    design: torch.Tensor  # [M, D] float32

    def __len__(self) -> int:
        return int(self.reward.shape[0])

    def index(self, idx: torch.Tensor) -> "Transitions":
        """The transitions at integer positions `idx` (a random batch, say)."""
        return Transitions(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def to(self, device: torch.device | str) -> "Transitions":
        """These transitions on `device` (a GPU's copy through pinned memory, see to_device)."""
        device = torch.device(device)
        return Transitions(**{f.name: to_device(getattr(self, f.name), device) for f in fields(self)})


def _tensor(column: pa.ChunkedArray, shape: tuple[int, ...]) -> torch.Tensor:
    """One writable copy of a column's values as a tensor of `shape` (Arrow buffers are read-only)."""
    arrays = []
    for chunk in column.chunks:
        if pa.types.is_fixed_size_list(chunk.type):
            chunk = chunk.flatten()
        arrays.append(chunk.to_numpy(zero_copy_only=not pa.types.is_boolean(chunk.type)))
    if len(arrays) == 1:
        values = arrays[0] if arrays[0].flags.writeable else arrays[0].copy()
    else:
        values = np.concatenate(arrays)
    return torch.from_numpy(values.reshape(shape))


def _as_ns(value: datetime | int | None) -> pa.Scalar | None:
    if value is None:
        return None
    if isinstance(value, datetime):
        value = int(value.timestamp() * 1e9)
    return pa.scalar(int(value), pa.timestamp("ns", tz="UTC"))


FILTER_COLUMNS = {"design_ids": "design_id", "source": "source", "since": "created_at", "until": "created_at",
                  "purpose": "provenance"}


def purposes(provenance: pa.ChunkedArray) -> list[str]:
    """The purpose of each episode from its provenance JSON ("training" where it has none)."""
    return [json.loads(text or "{}").get("purpose", DEFAULT_PURPOSE) for text in provenance.to_pylist()]


def _read(path: Path, table: str, columns: list[str]) -> pa.Table:
    with open_parquet(path) as pf:  # page checksums verified
        check_version(table, pf.schema_arrow.metadata, str(path))
        missing = [c for c in columns if c not in pf.schema_arrow.names]
        if missing:  # pyarrow would raise ArrowInvalid, which is not damage to the file
            raise StoreError(f"{path}: column {missing[0]!r} is missing; check the store with `sgmorph store validate`")
        with reading(path):
            return pf.read(columns=columns)


def _keep(table: pa.Table, filters: dict[str, Any]) -> np.ndarray | None:
    """Boolean mask of the episodes that pass the filters (None: all of them)."""
    mask = None
    tests = {
        "design_ids": lambda v: pc.is_in(table["design_id"], value_set=pa.array(list(v), pa.string())),
        "source": lambda v: pc.equal(table["source"], v),
        "since": lambda v: pc.greater_equal(table["created_at"], _as_ns(v)),
        "until": lambda v: pc.less(table["created_at"], _as_ns(v)),
        "purpose": lambda v: pa.array([p == v for p in purposes(table["provenance"])], pa.bool_()),
    }
    for name, value in filters.items():
        if value is not None:
            test = tests[name](value).to_numpy(zero_copy_only=False)
            mask = test if mask is None else mask & test
    return mask


def read_episodes(part: Partition, columns: list[str], **filters: Any) -> list[tuple[int, pa.Table, np.ndarray | None]]:
    """[(file position, episodes table with `columns`, keep mask or None)] of a partition's
    batches with any episode kept. Files are read in parallel (pyarrow releases the GIL)."""
    wanted = columns + sorted({FILTER_COLUMNS[k] for k, v in filters.items() if v is not None} - set(columns))
    with ThreadPoolExecutor(min(8, max(1, len(part.episodes)))) as pool:
        tables = list(pool.map(lambda path: _read(path, "episodes", wanted), part.episodes))
    out = []
    for pos, table in enumerate(tables):
        keep = _keep(table, filters)
        if keep is None or keep.any():
            out.append((pos, table, keep))
    return out


def load_partition(part: Partition, num_nodes: int, **filters: Any) -> Transitions:
    """All kept transitions of one partition (see Store.load_transitions)."""
    chosen = read_episodes(part, ["design", "num_steps"], **filters)
    with ThreadPoolExecutor(min(4, max(1, len(chosen)))) as pool:
        steps = list(pool.map(lambda c: _read(part.steps[c[0]], "steps", list(STEP_COLUMNS)), chosen))
    steps_parts, designs = [], []
    for (pos, meta, keep), table in zip(chosen, steps):
        lengths = meta["num_steps"].to_numpy()
        if int(lengths.sum()) != table.num_rows:
            raise StoreError(f"{part.steps[pos]}: {table.num_rows} rows but its episodes file says {lengths.sum()}")
        design = np.asarray(meta["design"].combine_chunks().flatten().to_numpy(), dtype=np.float32)
        design = np.repeat(design.reshape(meta.num_rows, -1), lengths, axis=0)
        if keep is not None and not keep.all():
            row_keep = np.repeat(keep, lengths)
            table, design = table.filter(pa.array(row_keep)), design[row_keep]
        steps_parts.append(table)
        designs.append(design)
    if not steps_parts:
        raise NothingMatches(f"no stored transitions of {part.family}/{part.morphology} match the filters")
    table = pa.concat_tables(steps_parts)
    m, n = table.num_rows, num_nodes
    return Transitions(
        obs_global=_tensor(table["observation.global"], (m, GLOBAL_DIM)),
        obs_nodes=_tensor(table["observation.nodes"], (m, n, NODE_DIM)),
        action=_tensor(table["action"], (m, n)),
        reward=_tensor(table["reward"], (m,)),
        next_obs_global=_tensor(table["next.observation.global"], (m, GLOBAL_DIM)),
        next_obs_nodes=_tensor(table["next.observation.nodes"], (m, n, NODE_DIM)),
        terminated=_tensor(table["terminated"], (m,)),
        truncated=_tensor(table["truncated"], (m,)),
        design=torch.from_numpy(np.concatenate(designs)),
    )


def start_states_of(part: Partition, num_nodes: int, **filters: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """(s0_global [E, 5], s0_nodes [E, N, 2]) of the kept episodes of one partition."""
    chosen = read_episodes(part, ["start.observation.global", "start.observation.nodes"], **filters)
    if not chosen:
        raise NothingMatches(f"no stored episodes of {part.family}/{part.morphology} match the filters")
    table = pa.concat_tables([meta if keep is None else meta.filter(pa.array(keep)) for _, meta, keep in chosen])
    e = table.num_rows
    g = table["start.observation.global"].combine_chunks().flatten().to_numpy()
    nodes = table["start.observation.nodes"].combine_chunks().flatten().to_numpy()
    return (torch.from_numpy(g.reshape(e, GLOBAL_DIM).copy()),
            torch.from_numpy(nodes.reshape(e, num_nodes, NODE_DIM).copy()))

