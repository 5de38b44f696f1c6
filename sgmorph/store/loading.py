"""Fast loading for training: steps of one morphology as torch tensors, start states, and
random batches across several morphologies.

Path: Parquet (pyarrow, multithreaded) → Arrow buffers → numpy views → torch.from_numpy,
with no Python loop over rows. Filters are applied to the (small) episodes table first;
steps files whose episodes are all filtered out are not read.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from datetime import datetime
from typing import Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import torch

from sgmorph.errors import StoreError
from sgmorph.store.episode import GLOBAL_DIM, NODE_DIM
from sgmorph.store.listing import Partition
from sgmorph.store.schema import check_version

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
        return Transitions(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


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


def read_episodes(
    part: Partition,
    design_ids: Sequence[str] | None = None,
    source: str | None = None,
    since: datetime | int | None = None,
    until: datetime | int | None = None,
) -> list[tuple[int, pa.Table, pa.Array]]:
    """[(file position, episodes table, keep mask)] of a partition's batches with any episode kept."""
    out = []
    for pos, path in enumerate(part.episodes):
        pf = pq.ParquetFile(path)
        check_version("episodes", pf.schema_arrow.metadata, str(path))
        table = pf.read()
        mask = pa.array(np.ones(table.num_rows, dtype=bool))
        if design_ids is not None:
            mask = pc.and_(mask, pc.is_in(table["design_id"], value_set=pa.array(list(design_ids), pa.string())))
        if source is not None:
            mask = pc.and_(mask, pc.equal(table["source"], source))
        if since is not None:
            mask = pc.and_(mask, pc.greater_equal(table["created_at"], _as_ns(since)))
        if until is not None:
            mask = pc.and_(mask, pc.less(table["created_at"], _as_ns(until)))
        if pc.any(mask).as_py():
            out.append((pos, table, mask))
    return out


def load_partition(part: Partition, num_nodes: int, **filters: object) -> Transitions:
    """All kept transitions of one partition (see Store.load_transitions)."""
    chosen = read_episodes(part, **filters)  # type: ignore[arg-type]
    steps_parts, designs, masks = [], [], []
    for pos, meta, keep in chosen:
        pf = pq.ParquetFile(part.steps[pos])
        check_version("steps", pf.schema_arrow.metadata, str(part.steps[pos]))
        table = pf.read(columns=list(STEP_COLUMNS))
        lengths = meta["num_steps"].to_numpy()
        if int(lengths.sum()) != table.num_rows:
            raise StoreError(f"{part.steps[pos]}: {table.num_rows} rows but its episodes file says {lengths.sum()}")
        design = np.asarray(meta["design"].combine_chunks().flatten().to_numpy(), dtype=np.float32)
        design = design.reshape(meta.num_rows, -1)
        row_keep = np.repeat(keep.to_numpy(zero_copy_only=False), lengths)
        if not row_keep.all():
            table = table.filter(pa.array(row_keep))
        steps_parts.append(table)
        designs.append(np.repeat(design, lengths, axis=0)[row_keep])
    if not steps_parts:
        raise StoreError(f"no stored transitions of {part.family}/{part.morphology} match the filters")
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


def start_states_of(part: Partition, num_nodes: int, **filters: object) -> tuple[torch.Tensor, torch.Tensor]:
    """(s0_global [E, 5], s0_nodes [E, N, 2]) of the kept episodes of one partition."""
    chosen = read_episodes(part, **filters)  # type: ignore[arg-type]
    if not chosen:
        raise StoreError(f"no stored episodes of {part.family}/{part.morphology} match the filters")
    tables = [meta.filter(keep) for _, meta, keep in chosen]
    table = pa.concat_tables(tables)
    e = table.num_rows
    g = np.array(table["start.observation.global"].combine_chunks().flatten().to_numpy())
    nodes = np.array(table["start.observation.nodes"].combine_chunks().flatten().to_numpy())
    return torch.from_numpy(g.reshape(e, GLOBAL_DIM)), torch.from_numpy(nodes.reshape(e, num_nodes, NODE_DIM))


class Replay:
    """Transitions of several morphologies in memory, for random batches across graphs
    (the generalist trains on batches from the current graph and 4 random others)."""

    def __init__(self, data: dict[tuple[str, str], Transitions]) -> None:
        if not data:
            raise StoreError("a replay needs transitions of at least one morphology")
        self.data = data

    @property
    def keys(self) -> list[tuple[str, str]]:
        return sorted(self.data)

    def random_keys(
        self, count: int, include: tuple[str, str] | None = None, generator: torch.Generator | None = None
    ) -> list[tuple[str, str]]:
        """`count` distinct morphologies (fewer if the replay holds fewer), `include` first."""
        others = [k for k in self.keys if k != include]
        order = torch.randperm(len(others), generator=generator).tolist()
        chosen = [others[i] for i in order[: count - (include is not None)]]
        return ([include] if include is not None else []) + chosen

    def sample(
        self, batch_size: int, keys: Sequence[tuple[str, str]] | None = None, generator: torch.Generator | None = None
    ) -> dict[tuple[str, str], Transitions]:
        """`batch_size` transitions drawn uniformly with replacement from each morphology in `keys`."""
        out = {}
        for key in keys if keys is not None else self.keys:
            data = self.data[key]
            idx = torch.randint(len(data), (batch_size,), generator=generator)
            out[key] = data.index(idx)
        return out
