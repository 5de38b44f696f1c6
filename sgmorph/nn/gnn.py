"""The message-passing GNN of the paper (section "Background: Graph Neural Networks").

For node i in round t = 0 .. T-1 (h_0 = 0, T = 4 rounds, sum aggregation):

    m_{j->i}  = M(h^j_t, e_{j->i})          = tanh(W_h h^j_t + W_e e_{j->i} + b_m)        message net
    m̂^i_t     = Σ_{j->i} m_{j->i}                                                        aggregation
    h^i_{t+1} = P(x^i, f^i, m̂^i_t, h^i_t)   = tanh(W_x [x^i, f^i] + W_m m̂^i_t + W_s h^i_t + b)  processing net
    o^i       = MLP(h^i_T), hidden (256, 256), ReLU                                       output net

x^i = s^g ++ s^i ++ ξ^i (++ a^i for Q) are the node inputs of a transition, f^i the fixed
body layout of node i and e_{j->i} the edge features (sgmorph.morphology.BODY_FEATURES,
EDGE_FEATURES). The processing and message nets are one tanh layer each (size 64). The
terms that do not change between rounds, W_x [x, f] + b and W_e e + b_m, are computed once
per forward pass; W_h h is computed per node before it is gathered onto the edges. In the
first round h_0 = 0, so its products W_h h_0 and W_s h_0 are skipped (they are zero), and
its messages depend on the edge features alone: m̂_0 and W_m m̂_0 are computed once per
graph of the batch, not once per transition (MessagePassing.first_message_term). tanh
is sgmorph.nn.activations.tanh (2 σ(2x) - 1, about three times torch.tanh's speed on the CPU).

The twin critics (GraphQ) are K such networks with stacked weights (sgmorph.nn.stacked):
every tensor of a pass has a leading twin dimension [K, nodes, ...], each product is one
batched product for all twins (K oneDNN products, stacked, where sgmorph.nn.onednn multiplies
with oneDNN), and the gathers and scatters over the graph run once, on the
[K, nodes, ...] tensor read as K disjoint copies of the batch's graph (gather, aggregate).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from sgmorph.morphology import BODY_FEATURES, EDGE_FEATURES
from sgmorph.nn.activations import tanh
from sgmorph.nn.graph_batch import GraphBatch
from sgmorph.nn.heads import split_mean_log_std
from sgmorph.nn.mlp import MLP
from sgmorph.nn.stacked import linear, stack_members


_COPIES: OrderedDict[tuple[int, int, int], tuple[Tensor, Tensor]] = OrderedDict()
COPIES_CACHED = 64
"""How many of the latest index tensors copies_index keeps its result for."""


def copies_index(index: Tensor, k: int, num_nodes: int) -> Tensor:
    """`index` [I] into the nodes of a batch, for K stacked copies of its nodes read as one node
    axis of K * num_nodes rows (copy j's nodes after copy j-1's): [K * I].

    Kept for the COPIES_CACHED latest index tensors, by identity: a batch's index tensors are
    those of its cached GraphStructure, the same objects at every update (a tenth of a small
    batch's update went into rebuilding them). The cache holds the index itself, so its id
    cannot be reused while it is there. Never an inference tensor (see graph_structure)."""
    key = (id(index), k, num_nodes)
    hit = _COPIES.get(key)
    if hit is not None:
        _COPIES.move_to_end(key)
        return hit[1]
    with torch.inference_mode(False):
        offsets = torch.arange(0, k * num_nodes, num_nodes, device=index.device).unsqueeze(1)
        flat = (index.unsqueeze(0) + offsets).reshape(-1)
    _COPIES[key] = (index, flat)
    if len(_COPIES) > COPIES_CACHED:
        _COPIES.popitem(last=False)
    return flat


def gather(values: Tensor, index: Tensor) -> Tensor:
    """The rows `index` [I] of per-node values [(K,) nodes, H] -> [(K,) I, H] (h^j onto the edges j -> i).

    The K twins' values are read as one node axis of K disjoint copies of the batch, so the
    gather is one index_select along the first dimension, the CPU's fast path (see aggregate)."""
    if values.dim() == 2:
        return values.index_select(0, index)
    k, n, h = values.shape
    return values.reshape(k * n, h).index_select(0, copies_index(index, k, n)).view(k, -1, h)


def aggregate(messages: Tensor, dst: Tensor, num_nodes: int) -> Tensor:
    """Sum aggregation m̂^i = Σ of the messages on edges into node i: [(K,) edges, M] -> [(K,) nodes, M].

    The K twins' messages are summed as one graph of K disjoint copies of the batch: one
    index_add_ along the first dimension, the CPU's fast path: a round's gather and aggregation
    run ×2.0-3.1 forward and ×2.3-2.9 forward and backward the index_select and index_add_
    along the node dimension of [K, nodes, M] (bench/aggregate.py, 2,560 nodes, 2 threads),
    with the same sums in the same order."""
    if messages.dim() == 2:
        return messages.new_zeros(num_nodes, messages.shape[-1]).index_add_(0, dst, messages)
    k, e, m = messages.shape
    flat = messages.new_zeros(k * num_nodes, m).index_add_(0, copies_index(dst, k, num_nodes), messages.reshape(k * e, m))
    return flat.view(k, num_nodes, m)


class MessageNet(nn.Module):
    """M(h^j, e_{j->i}) = tanh(W_h h^j + W_e e_{j->i} + b_m): what node j sends along edge j -> i."""

    def __init__(self, hidden_state: int, edge_features: int, message_size: int, k: int | None = None) -> None:
        super().__init__()
        self.state = linear(hidden_state, message_size, bias=False, k=k)
        self.edge = linear(edge_features, message_size, k=k)

    def edge_term(self, edge_attr: Tensor) -> Tensor:
        """W_e e + b_m [(K,) edges, M], the same in every round."""
        return self.edge(edge_attr)

    def forward(self, h: Tensor | None, edge_term: Tensor, src: Tensor) -> Tensor:
        """Messages [(K,) edges, M] from the hidden states h [(K,) nodes, H] of the edges' sources
        (h None: h_0 = 0, whose product W_h h_0 is zero and is skipped)."""
        if h is None:
            return tanh(edge_term)
        return tanh(gather(self.state(h), src) + edge_term)


class ProcessingNet(nn.Module):
    """P(x^i, f^i, m̂^i, h^i) = tanh(W_x [x^i, f^i] + W_m m̂^i + W_s h^i + b): the next hidden state."""

    def __init__(self, in_features: int, message_size: int, hidden_state: int, k: int | None = None) -> None:
        super().__init__()
        self.input = linear(in_features, hidden_state, k=k)
        self.message = linear(message_size, hidden_state, bias=False, k=k)
        self.state = linear(hidden_state, hidden_state, bias=False, k=k)

    def input_term(self, x: Tensor, body: Tensor) -> Tensor:
        """W_x [x, f] + b [(K,) nodes, H], the same in every round (x [nodes, F] is shared by the K nets)."""
        return self.input(torch.cat([x, body.to(x.dtype)], dim=-1))

    def message_term(self, m_hat: Tensor) -> Tensor:
        """W_m m̂ [(K,) nodes, H]."""
        return self.message(m_hat)

    def forward(self, input_term: Tensor, message_term: Tensor, h: Tensor | None) -> Tensor:
        """h_{t+1} [(K,) nodes, H] from W_x [x, f] + b, W_m m̂ and h (h None: h_0 = 0, whose
        product W_s h_0 is skipped)."""
        if h is None:
            return tanh(input_term + message_term)
        return tanh(input_term + message_term + self.state(h))


class MessagePassing(nn.Module):
    """T rounds of message and processing nets over a whole batch: node inputs x -> h_T [nodes, hidden]
    (K networks with stacked weights when k is given: -> [K, nodes, hidden])."""

    def __init__(self, in_features: int, hidden_state: int, message_size: int, rounds: int,
                 k: int | None = None) -> None:
        super().__init__()
        if rounds < 1:
            raise ValueError("message passing needs at least one round")
        self.rounds, self.hidden_state = rounds, hidden_state
        self.processing = ProcessingNet(in_features + len(BODY_FEATURES), message_size, hidden_state, k)
        self.message = MessageNet(hidden_state, len(EDGE_FEATURES), message_size, k)

    def forward(self, x: Tensor, batch: GraphBatch) -> Tensor:
        """h_T of every node; x [nodes, in_features], the body layout and edges from the batch."""
        s = batch.structure
        input_term = self.processing.input_term(x, s.node_attr)
        h = self.processing(input_term, self.first_message_term(batch, x.dtype), None)  # h_0 = 0
        edge_term = self.message.edge_term(s.edge_attr.to(x.dtype))
        for _ in range(self.rounds - 1):
            m_hat = aggregate(self.message(h, edge_term, s.src), s.dst, x.shape[0])
            h = self.processing(input_term, self.processing.message_term(m_hat), h)
        return h

    def first_message_term(self, batch: GraphBatch, dtype: torch.dtype) -> Tensor:
        """W_m m̂_0 [(K,) nodes, H] of round 0. With h_0 = 0 a message is tanh(W_e e + b_m), a
        function of its edge's features alone, so m̂_0 and its product are the same for every
        transition of a graph: computed once per group, on the batch's prototype (one
        transition of each), and copied to every transition's nodes."""
        s = batch.structure
        edge_term = self.message.edge_term(s.prototype_edge_attr.to(dtype))
        m_hat = aggregate(self.message(None, edge_term, s.prototype_src), s.prototype_dst, s.num_prototype_nodes)
        return gather(self.processing.message_term(m_hat), s.node_prototype)


@dataclass(frozen=True)
class GNNShape:
    """Sizes of a message-passing network and its output net (paper, Appendix table (b))."""

    hidden_state: int = 64
    message_size: int = 64
    rounds: int = 4
    output_hidden: tuple[int, ...] = (256, 256)

    def message_passing(self, in_features: int, k: int | None = None) -> MessagePassing:
        return MessagePassing(in_features, self.hidden_state, self.message_size, self.rounds, k)

    def output(self, out_features: int, k: int | None = None) -> MLP:
        return MLP(self.hidden_state, self.output_hidden, out_features, k)


class GraphPolicy(nn.Module):
    """Per-node tanh-Gaussian policy: one (mean, log-std) per node, i.e. per joint."""

    def __init__(
        self, in_features: int, shape: GNNShape = GNNShape(), log_std_bounds: tuple[float, float] = (-20.0, 2.0)
    ) -> None:
        super().__init__()
        self.gnn = shape.message_passing(in_features)
        self.output = shape.output(2)
        self.log_std_bounds = log_std_bounds

    def forward(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        """(mean [nodes], log_std [nodes]) of the pre-tanh Gaussian of every node's action."""
        out = self.output(self.gnn(batch.x, batch))
        mean, log_std = split_mean_log_std(out, *self.log_std_bounds)
        return mean.squeeze(-1), log_std.squeeze(-1)


class GraphQ(nn.Module):
    """Twin per-node Q networks (node input ++ the node's action); Q of a transition = node average.

    The K twins are independent networks computed in one pass with stacked weights. A state
    dict of K separate networks (keys `gnns.{k}.…` and `outputs.{k}.…`, the layout before the
    weights were stacked) loads too: its tensors are stacked on the way in.
    """

    def __init__(self, in_features: int, shape: GNNShape = GNNShape(), k: int = 2) -> None:
        super().__init__()
        self.k = k
        self.gnn = shape.message_passing(in_features + 1, k)
        self.output = shape.output(1, k)
        self.register_load_state_dict_pre_hook(_stack_separate_twins)

    def forward(self, batch: GraphBatch, action: Tensor) -> Tensor:
        """Node-level Q values [K, nodes] for per-node actions [nodes]."""
        x = torch.cat([batch.x, action.unsqueeze(-1)], dim=-1)
        return self.output(self.gnn(x, batch)).squeeze(-1)


SEPARATE_TWINS = {"gnn.": "gnns.", "output.": "outputs."}
"""Prefix of a stacked GraphQ submodule -> prefix of its K separate members in older checkpoints."""


def separate_twin_names(critic: GraphQ) -> list[str]:
    """The parameter names of `critic` laid out as K separate networks, in their registration
    order (all of twin 0's message passing, twin 1's, ..., then the output nets likewise)."""
    names = [name for name, _ in critic.named_parameters()]
    return [f"{old}{k}.{name[len(new):]}" for new, old in SEPARATE_TWINS.items()
            for k in range(critic.k) for name in names if name.startswith(new)]


def _stack_separate_twins(module: GraphQ, state: dict[str, Tensor], prefix: str, *_: object) -> None:
    """load_state_dict pre-hook: the keys of K separate twin networks as stacked weights."""
    for new, old in SEPARATE_TWINS.items():
        if f"{prefix}{old}0." in {key[: len(prefix) + len(old) + 2] for key in state}:
            stack_members(state, [f"{prefix}{old}{k}." for k in range(module.k)], prefix + new)
