"""The twin critics' gathers and sum aggregations (sgmorph.nn.gnn.gather, aggregate: K stacked
copies of the nodes read as one node axis) against the same operations along the node
dimension of [K, nodes, H] (index_select and index_add_ on dim -2), forward and backward,
on the Graph-SAC update's batch (640 transitions: 128 of each of hc2, hc3b, hc4, hc5f, hc6,
so 2,560 nodes and 3,840 edges, K = 2, 64 features), in turn in one process; both give the
same values, to the bit (asserted).

    python -m bench.aggregate [--runs 7] [--calls 200] [--threads 2]
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from bench.args import arguments
from bench.op_rates import Parts, part_rates, report
from sgmorph.morphology import load_family
from sgmorph.nn.gnn import aggregate, gather
from sgmorph.nn.graph_batch import graph_structure

MORPHOLOGIES = ("hc2", "hc3b", "hc4", "hc5f", "hc6")
K, FEATURES = 2, 64


def node_dim_gather(values: Tensor, index: Tensor) -> Tensor:
    return values.index_select(-2, index)


def node_dim_aggregate(messages: Tensor, dst: Tensor, num_nodes: int) -> Tensor:
    return messages.new_zeros(messages.shape[0], num_nodes, messages.shape[-1]).index_add_(-2, dst, messages)


def message_round(gather_fn: Callable[[Tensor, Tensor], Tensor], aggregate_fn: Callable[[Tensor, Tensor, int], Tensor],
                  h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
    """h [K, nodes, H] onto the edges and summed back into the nodes, as one round does."""
    return aggregate_fn(gather_fn(h, src), dst, h.shape[1])


def main() -> None:
    args = arguments(__doc__, runs=7, calls=200, threads=2)
    torch.set_num_threads(args.threads)
    family = load_family("halfcheetah")
    s = graph_structure(tuple((family.morphology(m).graph, 128) for m in MORPHOLOGIES))
    h = torch.randn(K, s.num_nodes, FEATURES, generator=torch.Generator().manual_seed(0)).requires_grad_()
    variants = {"node dimension": (node_dim_gather, node_dim_aggregate), "sgmorph": (gather, aggregate)}
    outputs = [message_round(*fns, h.detach(), s.src, s.dst) for fns in variants.values()]
    assert torch.equal(outputs[0], outputs[1]), "sgmorph's gather and aggregate differ"
    grad = torch.randn_like(outputs[0])

    def parts(gather_fn: Callable[[Tensor, Tensor], Tensor], aggregate_fn: Callable[[Tensor, Tensor, int], Tensor]) -> Parts:
        return {"forward": lambda: message_round(gather_fn, aggregate_fn, h.detach(), s.src, s.dst),
                "forward_backward": lambda: torch.autograd.grad(
                    message_round(gather_fn, aggregate_fn, h, s.src, s.dst), h, grad)}

    rates = part_rates({name: parts(*fns) for name, fns in variants.items()}, args.runs, args.calls)
    print(report(rates, "node dimension", "sgmorph", "ratio_to_node_dimension", args.threads,
                 nodes=s.num_nodes, edges=int(s.src.shape[0])))


if __name__ == "__main__":
    main()
