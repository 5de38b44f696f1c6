"""The message-passing GNN of the paper (section "Background: Graph Neural Networks").

Per node i and round t (h_0 = 0, T = 4 rounds):

    m^j_t     = tanh(W_h h^j_t + W_e e_{j->i} + b_m)             message net, size 64
    m̂^i_t     = sum over edges j->i of m^j_t                       sum aggregation
    h^i_{t+1} = tanh(W_x [s^i, ξ^i] + W_m m̂^i_t + W_s h^i_t + b)   processing net, size 64
    o^i       = MLP(h^i_T), hidden (256, 256), ReLU                  output net

The processing and message nets are one tanh layer each; their first layer is split
by input so the node-input term W_x x is computed once for all rounds, and W_h h is
computed per node before it is gathered onto the edges.
"""

from __future__ import annotations

import time
from functools import lru_cache
from typing import Any, Callable

import torch
from torch import Tensor, nn

from sgmorph.nn.graph_batch import GraphBatch
from sgmorph.nn.heads import split_mean_log_std
from sgmorph.nn.mlp import MLP, WeightGrad, linear


class _Tanh(torch.autograd.Function):
    """tanh(x) computed as 2 sigmoid(2x) - 1, with the fused tanh backward."""

    @staticmethod
    def forward(ctx: Any, x: Tensor) -> Tensor:
        y = torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


def sigmoid_tanh(x: Tensor) -> Tensor:
    """tanh(x) as 2 sigmoid(2x) - 1 (absolute error ~1e-7), with the fused tanh backward."""
    return _Tanh.apply(x)


@lru_cache(maxsize=1)
def faster_tanh() -> Callable[[Tensor], Tensor]:
    """torch.tanh, or sigmoid_tanh where that runs at least twice as fast on this CPU; timed
    once per process (best of 5 on 64k floats), when the first message-passing net is built.

    It depends on the CPU: on the AMD EPYC host of docs/benchmarks.md torch.tanh was ~6x
    slower than torch.sigmoid, on the Intel Xeon host the sigmoid form is ~6x slower than
    torch.tanh. The 2x margin keeps the answer stable from run to run on one machine.
    """
    x = torch.randn(65_536, generator=torch.Generator().manual_seed(0))

    def best(f: Callable[[Tensor], Tensor]) -> float:
        f(x)  # warm-up: thread pool, allocator
        times = []
        for _ in range(5):
            start = time.perf_counter()
            f(x)
            times.append(time.perf_counter() - start)
        return min(times)

    with torch.no_grad():
        return sigmoid_tanh if 2.0 * best(sigmoid_tanh) <= best(torch.tanh) else torch.tanh


def aggregate(messages: Tensor, dst: Tensor, num_nodes: int) -> Tensor:
    """Sum aggregation m̂^i = sum of the messages on edges into node i: [edges, M] -> [nodes, M]."""
    return messages.new_zeros(num_nodes, messages.shape[-1]).index_add_(0, dst, messages)


class MessagePassing(nn.Module):
    """Processing and message nets, repeated for `rounds` rounds: node inputs -> h_T [nodes, hidden]."""

    def __init__(self, in_features: int, hidden_state: int, message_size: int, rounds: int) -> None:
        super().__init__()
        if rounds < 1:
            raise ValueError("message passing needs at least one round")
        self.rounds = rounds
        self.process_input = nn.Linear(in_features, hidden_state)
        self.process_message = nn.Linear(message_size, hidden_state, bias=False)
        self.process_state = nn.Linear(hidden_state, hidden_state, bias=False)
        self.message_state = nn.Linear(hidden_state, message_size, bias=False)
        self.message_edge = nn.Linear(1, message_size)
        self.tanh = faster_tanh()  # the message and hidden-state activation

    def forward(self, x: Tensor, batch: GraphBatch, weight_grad: WeightGrad = "all") -> Tensor:
        """Run the message-passing rounds over the whole batch at once."""
        s = batch.structure
        xp = linear(self.process_input, x, weight_grad)  # [nodes, H], the same in every round
        ep = linear(self.message_edge, s.edge_attr.to(x.dtype), weight_grad)  # [edges, M]
        messages = self.tanh(ep)  # round 1: h_0 = 0, so only the edge term is left
        h = self.tanh(xp + linear(self.process_message, aggregate(messages, s.dst, x.shape[0]), weight_grad))
        for _ in range(self.rounds - 1):
            messages = self.tanh(ep + linear(self.message_state, h, weight_grad).index_select(0, s.src))
            m_hat = aggregate(messages, s.dst, x.shape[0])
            h = self.tanh(xp + linear(self.process_message, m_hat, weight_grad) + linear(self.process_state, h, weight_grad))
        return h


class GraphPolicy(nn.Module):
    """Per-node tanh-Gaussian policy: one (mean, log-std) per node, i.e. per joint."""

    def __init__(
        self,
        in_features: int,
        hidden_state: int = 64,
        message_size: int = 64,
        rounds: int = 4,
        output_hidden: tuple[int, ...] = (256, 256),
        log_std_bounds: tuple[float, float] = (-20.0, 2.0),
    ) -> None:
        super().__init__()
        self.gnn = MessagePassing(in_features, hidden_state, message_size, rounds)
        self.output = MLP(hidden_state, output_hidden, 2)
        self.log_std_bounds = log_std_bounds

    def forward(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        """(mean [nodes], log_std [nodes]) of the pre-tanh Gaussian of every node's action."""
        out = self.output(self.gnn(batch.x, batch))
        mean, log_std = split_mean_log_std(out, *self.log_std_bounds)
        return mean.squeeze(-1), log_std.squeeze(-1)


class GraphQ(nn.Module):
    """Twin per-node Q networks (node input ++ the node's action); Q of a transition = node average."""

    def __init__(
        self,
        in_features: int,
        hidden_state: int = 64,
        message_size: int = 64,
        rounds: int = 4,
        output_hidden: tuple[int, ...] = (256, 256),
        k: int = 2,
    ) -> None:
        super().__init__()
        self.gnns = nn.ModuleList(MessagePassing(in_features + 1, hidden_state, message_size, rounds) for _ in range(k))
        self.outputs = nn.ModuleList(MLP(hidden_state, output_hidden, 1) for _ in range(k))

    def forward(self, batch: GraphBatch, action: Tensor, weight_grad: WeightGrad = "all") -> Tensor:
        """Node-level Q values [K, nodes] for per-node actions [nodes] (weight_grad: see nn.mlp.linear)."""
        x = torch.cat([batch.x, action.unsqueeze(-1)], dim=-1)
        return torch.stack([out(gnn(x, batch, weight_grad), weight_grad).squeeze(-1) for gnn, out in zip(self.gnns, self.outputs)])
