"""Batches of transitions from several morphology graphs as one flat node tensor.

The nodes of every transition are laid out one after another (transition-major, node
order of the graph inside), and one global edge index joins them. Besides the node inputs
x (states and design), a batch carries each graph's fixed body-layout features f^i and its
edge features, from the graph itself (MorphGraph.body_features, MorphGraph.edges). A batch is made of
*groups*: all transitions of one group share a graph. The index tensors of a group
layout are built with tensor arithmetic (edge index of the graph + node offset per
transition, no Python loop over transitions) and cached, so the per-step cost of a
batch is only the concatenation of its node features. Cached index tensors are plain
tensors even when first built under torch.inference_mode, so a layout first met while
scoring designs serves autograd later (a gradient search on the same designs and states).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from sgmorph.morphology import DesignSpace, MorphGraph, Morphology
from sgmorph.nn.device import to_device


@dataclass(frozen=True)
class GraphStructure:
    """Index tensors of a batch layout: which nodes exchange messages and which transition owns a node."""

    src: Tensor
    """[E] int64 source node of each edge."""
    dst: Tensor
    """[E] int64 target node of each edge."""
    edge_attr: Tensor
    """[E, len(EDGE_FEATURES)] float32 edge features e_{j->i} (MorphGraph.edges)."""
    node_attr: Tensor
    """[num_nodes, len(BODY_FEATURES)] float32 fixed node features f^i, the body layout (MorphGraph.body_features)."""
    graph_of_node: Tensor
    """[num_nodes] int64 index of the transition a node belongs to."""
    nodes_of_graph: Tensor
    """[num_graphs] float32 number of nodes of each transition (the divisor of node_mean)."""
    layout: tuple[tuple[MorphGraph, int], ...]
    """(graph, transitions) of each group, in order."""
    prototype_src: Tensor
    """[E_p] int64 source node of each edge of the *prototype*: one transition of each group."""
    prototype_dst: Tensor
    """[E_p] int64 target node of each prototype edge."""
    prototype_edge_attr: Tensor
    """[E_p, len(EDGE_FEATURES)] float32 features of the prototype edges."""
    node_prototype: Tensor
    """[num_nodes] int64 the prototype node each node is a copy of (same group, same graph node)."""

    @property
    def groups(self) -> tuple[tuple[int, int], ...]:
        """(transitions, nodes per transition) of each group, in order."""
        return tuple((m, g.num_nodes) for g, m in self.layout)

    @property
    def num_graphs(self) -> int:
        return sum(m for m, _ in self.groups)

    @property
    def num_nodes(self) -> int:
        return int(self.graph_of_node.shape[0])

    @property
    def num_prototype_nodes(self) -> int:
        return sum(g.num_nodes for g, _ in self.layout)


@lru_cache(maxsize=512)
def graph_structure(layout: tuple[tuple[MorphGraph, int], ...], device: torch.device = torch.device("cpu")) -> GraphStructure:
    """The (cached) index tensors for groups of (graph, number of transitions), on `device`
    (built once per layout and device, so a GPU batch copies no index to the GPU; a new
    layout is one asynchronous copy from pinned memory). Never inference tensors: the cache
    outlives the torch.inference_mode it may be called in, and autograd cannot save those."""
    with torch.inference_mode(False):
        return _build_structure(layout, device)


def _build_structure(layout: tuple[tuple[MorphGraph, int], ...], device: torch.device) -> GraphStructure:
    src, dst, attr, body, owner, sizes = [], [], [], [], [], []
    p_src, p_dst, p_attr, prototype = [], [], [], []
    node_offset = graph_offset = prototype_offset = 0
    for graph, m in layout:
        n = graph.num_nodes
        edge_index, features = graph.edges()
        ei, edge_features = torch.from_numpy(edge_index), torch.from_numpy(features)
        offsets = torch.arange(m, dtype=torch.int64).mul_(n).add_(node_offset).unsqueeze(1)  # [m, 1]
        src.append((ei[0].unsqueeze(0) + offsets).reshape(-1))
        dst.append((ei[1].unsqueeze(0) + offsets).reshape(-1))
        attr.append(edge_features.repeat(m, 1))
        body.append(torch.from_numpy(graph.body_features()).repeat(m, 1))
        owner.append(torch.arange(graph_offset, graph_offset + m).repeat_interleave(n))
        sizes.append(torch.full((m,), float(n)))
        p_src.append(ei[0] + prototype_offset)
        p_dst.append(ei[1] + prototype_offset)
        p_attr.append(edge_features)
        prototype.append(torch.arange(prototype_offset, prototype_offset + n).repeat(m))
        node_offset += m * n
        graph_offset += m
        prototype_offset += n
    return GraphStructure(
        src=to_device(torch.cat(src), device),
        dst=to_device(torch.cat(dst), device),
        edge_attr=to_device(torch.cat(attr), device),
        node_attr=to_device(torch.cat(body), device),
        graph_of_node=to_device(torch.cat(owner), device),
        nodes_of_graph=to_device(torch.cat(sizes), device),
        layout=layout,
        prototype_src=to_device(torch.cat(p_src), device),
        prototype_dst=to_device(torch.cat(p_dst), device),
        prototype_edge_attr=to_device(torch.cat(p_attr), device),
        node_prototype=to_device(torch.cat(prototype), device),
    )


def node_inputs(obs_global: Tensor, obs_nodes: Tensor, design_features: Tensor) -> Tensor:
    """Per-node GNN input s^g ++ s^i ++ ξ^i: [M, 5], [M, N, 2], [M, N, d] or [N, d] -> [M * N, 5 + 2 + d]."""
    m, n, _ = obs_nodes.shape
    g = obs_global.unsqueeze(1).expand(m, n, obs_global.shape[-1])
    f = design_features.expand(m, n, design_features.shape[-1])
    return torch.cat([g, obs_nodes, f], dim=-1).reshape(m * n, -1)


def design_features(design_space: DesignSpace, designs: Tensor | np.ndarray) -> Tensor:
    """Per-node normalised design features ξ^i in torch: designs [..., dim] -> [..., N, d] float32
    (on the device of `designs`)."""
    designs = torch.as_tensor(designs, dtype=torch.float32)
    low = torch.as_tensor(design_space.low, dtype=torch.float32, device=designs.device)
    high = torch.as_tensor(design_space.high, dtype=torch.float32, device=designs.device)
    unit = 2.0 * (designs - low) / (high - low) - 1.0
    return unit.reshape(*unit.shape[:-1], len(design_space.node_names), design_space.params_per_node)


@dataclass(frozen=True)
class GraphGroup:
    """Transitions that share one graph: observations and the per-node design features."""

    graph: MorphGraph
    obs_global: Tensor
    """[M, 5]"""
    obs_nodes: Tensor
    """[M, N, 2]"""
    design_features: Tensor
    """[M, N, d], or [N, d] when all M transitions share one design."""


@dataclass(frozen=True)
class GraphBatch:
    """Node inputs x [num_nodes, F] of a batch of transitions and its index tensors."""

    x: Tensor
    structure: GraphStructure

    @classmethod
    def from_groups(cls, groups: Sequence[GraphGroup]) -> "GraphBatch":
        """One batch from several groups (graphs may differ between groups)."""
        layout = tuple((g.graph, int(g.obs_nodes.shape[0])) for g in groups)
        x = torch.cat([node_inputs(g.obs_global, g.obs_nodes, g.design_features) for g in groups])
        return cls(x, graph_structure(layout, x.device))

    @classmethod
    def from_morphology(
        cls, morphology: Morphology, obs_global: Tensor, obs_nodes: Tensor, design_features: Tensor
    ) -> "GraphBatch":
        """A batch of M transitions of one morphology (obs_global [M, 5], obs_nodes [M, N, 2])."""
        return cls.from_groups([GraphGroup(morphology.graph, obs_global, obs_nodes, design_features)])

    @classmethod
    def from_design_grid(
        cls, graph: MorphGraph, design_features: Tensor, obs_global: Tensor, obs_nodes: Tensor
    ) -> "GraphBatch":
        """All P x K pairs of P designs ([P, N, d]) and K states ([K, 5], [K, N, 2]); transition p * K + k."""
        p, k = design_features.shape[0], obs_global.shape[0]
        group = GraphGroup(
            graph,
            obs_global.repeat(p, 1),
            obs_nodes.repeat(p, 1, 1),
            design_features.repeat_interleave(k, dim=0),
        )
        return cls.from_groups([group])

    def with_x(self, x: Tensor) -> "GraphBatch":
        """The same layout with other node inputs (e.g. next states)."""
        return GraphBatch(x, self.structure)

    @property
    def num_graphs(self) -> int:
        return self.structure.num_graphs

    def node_mean(self, values: Tensor) -> Tensor:
        """Average per-node values [..., num_nodes] over the nodes of each transition -> [..., num_graphs].

        Graphs of several sizes: the sum over each transition's nodes (index_add_ by owner) over
        their number, three operations where a mean per group took a dozen each way."""
        s = self.structure
        if len(s.layout) == 1:  # one graph: a plain reshape
            (m, n), = s.groups
            return values.reshape(*values.shape[:-1], m, n).mean(dim=-1)
        rows = values.reshape(-1, values.shape[-1])
        sums = rows.new_zeros(rows.shape[0], s.num_graphs).index_add_(1, s.graph_of_node, rows)
        return (sums / s.nodes_of_graph.to(values.dtype)).reshape(*values.shape[:-1], s.num_graphs)

    def split_nodes(self, values: Tensor) -> list[Tensor]:
        """Per-node values [num_nodes] back to one [M, N] tensor per group."""
        sizes = [m * n for m, n in self.structure.groups]
        return [v.reshape(m, n) for v, (m, n) in zip(values.split(sizes), self.structure.groups)]
