"""In-memory replay buffers: a flat one for the specialist, one of (G, ξ) buckets for the generalist."""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from sgmorph.morphology import MorphGraph
from sgmorph.nn.device import CPU, to_device
from sgmorph.nn.graph_batch import GraphBatch, GraphGroup, node_inputs


def flat_obs(obs_global: Tensor, obs_nodes: Tensor) -> Tensor:
    """The specialist's flat observation: global (5) then node-major (q, qdot) pairs -> [M, 5 + 2N]."""
    return torch.cat([obs_global, obs_nodes.reshape(obs_nodes.shape[0], -1)], dim=-1)


@dataclass(frozen=True)
class Batch:
    """A batch of flat transitions for MLP SAC."""

    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    terminated: Tensor


class ReplayBuffer:
    """A fixed-capacity ring buffer of flat transitions (float32, terminated as 0/1) on `device`:
    added transitions are copied there once (through pinned memory to a GPU), and batches are
    gathered there with indices drawn there, so an update never crosses to the host."""

    def __init__(self, obs_dim: int, action_dim: int, capacity: int, device: torch.device = CPU) -> None:
        self.capacity, self.device = capacity, device
        self.obs = torch.zeros(capacity, obs_dim, device=device)
        self.action = torch.zeros(capacity, action_dim, device=device)
        self.reward = torch.zeros(capacity, device=device)
        self.next_obs = torch.zeros(capacity, obs_dim, device=device)
        self.terminated = torch.zeros(capacity, device=device)
        self.size = 0
        self._next = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: Tensor, action: Tensor, reward: Tensor, next_obs: Tensor, terminated: Tensor) -> None:
        """Append M transitions (all arguments have M rows), overwriting the oldest when full."""
        m = obs.shape[0]
        if m > self.capacity:
            obs, action, reward, next_obs, terminated = (
                t[-self.capacity :] for t in (obs, action, reward, next_obs, terminated)
            )
            m = self.capacity
        idx = (torch.arange(m, device=self.device) + self._next) % self.capacity
        self.obs[idx] = to_device(obs.float(), self.device)
        self.action[idx] = to_device(action.float(), self.device)
        self.reward[idx] = to_device(reward.float(), self.device)
        self.next_obs[idx] = to_device(next_obs.float(), self.device)
        self.terminated[idx] = to_device(terminated.float(), self.device)
        self._next = (self._next + m) % self.capacity
        self.size = min(self.size + m, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> Batch:
        """Uniformly random transitions (with replacement); `generator` is on the buffer's device."""
        return self.batch(self.indices(batch_size, generator))

    def indices(self, batch_size: int, generator: torch.Generator | None = None) -> Tensor:
        """`batch_size` uniformly random positions (with replacement), drawn on the buffer's device."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return torch.randint(self.size, (batch_size,), generator=generator, device=self.device)

    def batch(self, idx: Tensor) -> Batch:
        """The transitions at positions `idx`."""
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx], self.terminated[idx])


@dataclass(frozen=True)
class GraphTransitions:
    """A Graph-SAC batch: states as a GraphBatch, next-state node inputs in the same layout."""

    batch: GraphBatch
    next_x: Tensor
    """[nodes, F] node inputs of s_{t+1}."""
    action: Tensor
    """[nodes] each node's action."""
    reward: Tensor
    """[transitions]"""
    terminated: Tensor
    """[transitions] 0/1"""
    discount: Tensor | None = None
    """[transitions] γ^k of n-step targets (k steps summed in `reward`); None: one-step, γ."""
    return_to_go: Tensor | None = None
    """[transitions] Monte-Carlo returns-to-go, for the design head (graph_sac.mc_head)."""

    @property
    def next_batch(self) -> GraphBatch:
        return self.batch.with_x(self.next_x)


@dataclass(frozen=True)
class Bucket:
    """All stored transitions of one (G, ξ) pair (every tensor on one device)."""

    key: str
    graph: MorphGraph
    design_features: Tensor  # [N, d]
    obs_global: Tensor  # [M, 5]
    obs_nodes: Tensor  # [M, N, 2]
    action: Tensor  # [M, N]
    reward: Tensor  # [M]
    next_obs_global: Tensor
    next_obs_nodes: Tensor
    terminated: Tensor  # [M] float 0/1
    discount: Tensor | None = None  # [M] γ^k of n-step targets (reward then sums k steps)
    return_to_go: Tensor | None = None  # [M]

    def __len__(self) -> int:
        return int(self.reward.shape[0])

    @property
    def device(self) -> torch.device:
        return self.reward.device


class GraphReplay:
    """The generalist's replay: buckets of (G, ξ); a batch takes the same number of transitions
    from each of several buckets (paper: 128 from the current morphology + 4 random ones).

    A batch's groups are ordered by graph (graphs in the order they first appear among the
    buckets), not by the order the buckets were drawn in: its layout, the key of the cached
    index tensors (sgmorph.nn.graph_batch.graph_structure), is then one of the few multisets
    of graphs rather than one of the many orderings of them, so nearly every batch finds its
    layout cached. The losses are means over the batch's transitions, whatever their order.
    """

    def __init__(self, buckets: Sequence[Bucket]) -> None:
        self.buckets = [b for b in buckets if len(b) > 0]
        if not self.buckets:
            raise ValueError("the generalist's replay needs at least one non-empty bucket")
        ranks: dict[MorphGraph, int] = {}
        for b in self.buckets:
            ranks.setdefault(b.graph, len(ranks))
        self._graph_rank = [ranks[b.graph] for b in self.buckets]

    def __len__(self) -> int:
        return sum(len(b) for b in self.buckets)

    def choose(self, count: int, current: int | None, rng: random.Random) -> list[int]:
        """`count` bucket indices: `current` first (if given), the rest random, distinct where possible."""
        chosen = [] if current is None else [current]
        others = [i for i in range(len(self.buckets)) if i != current]
        need = count - len(chosen)
        if len(others) >= need:
            chosen += rng.sample(others, need)
        else:
            chosen += others + rng.choices(range(len(self.buckets)), k=need - len(others))
        return chosen

    def by_graph(self, chosen: Sequence[int]) -> list[int]:
        """The positions in `chosen` (bucket indices) in the order of a batch's groups: by
        graph, and in the order chosen within a graph."""
        return sorted(range(len(chosen)), key=lambda k: self._graph_rank[chosen[k]])

    def sample(
        self,
        per_bucket: int,
        buckets: int,
        current: int | None = None,
        rng: random.Random | None = None,
        generator: torch.Generator | None = None,
    ) -> GraphTransitions:
        """`per_bucket` random transitions from each of `buckets` buckets (choose), as one
        GraphTransitions with its groups ordered by graph (by_graph); the buckets are chosen on
        the host (`rng`), the rows on the buckets' device (`generator` is on that device, the
        rows drawn in the order the buckets were chosen), so no index crosses between them."""
        rng = rng or random.Random()
        chosen = self.choose(buckets, current, rng)
        picks = [self.buckets[i] for i in chosen]
        idx = [torch.randint(len(b), (per_bucket,), generator=generator, device=b.device) for b in picks]
        order = self.by_graph(chosen)
        return transitions_of([picks[k] for k in order], [idx[k] for k in order])


def transitions_of(buckets: Sequence[Bucket], idx: Sequence[Tensor]) -> GraphTransitions:
    """Rows `idx[k]` of bucket k, as one batch (groups in bucket order)."""
    groups = [GraphGroup(b.graph, b.obs_global[i], b.obs_nodes[i], b.design_features) for b, i in zip(buckets, idx)]
    batch = GraphBatch.from_groups(groups)
    next_x = torch.cat(
        [node_inputs(b.next_obs_global[i], b.next_obs_nodes[i], b.design_features) for b, i in zip(buckets, idx)]
    )
    return GraphTransitions(
        batch=batch,
        next_x=next_x,
        action=torch.cat([b.action[i].reshape(-1) for b, i in zip(buckets, idx)]),
        reward=torch.cat([b.reward[i] for b, i in zip(buckets, idx)]),
        terminated=torch.cat([b.terminated[i] for b, i in zip(buckets, idx)]),
        discount=_cat_optional([b.discount for b in buckets], idx),
        return_to_go=_cat_optional([b.return_to_go for b in buckets], idx),
    )


def _cat_optional(columns: Sequence[Tensor | None], idx: Sequence[Tensor]) -> Tensor | None:
    """Rows `idx[k]` of column k, concatenated; None unless every bucket has the column."""
    if any(c is None for c in columns):
        return None
    return torch.cat([c[i] for c, i in zip(columns, idx)])
