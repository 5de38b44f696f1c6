"""The twin critics' gathers and sum aggregations (sgmorph.nn.gnn.gather, aggregate: K stacked
copies of the nodes read as one node axis) against the same operations along the node
dimension of [K, nodes, H] (index_select and index_add_ on dim -2), forward and backward,
on the Graph-SAC update's batch (640 transitions: 128 of each of hc2, hc3b, hc4, hc5f, hc6,
so 2,560 nodes and 3,840 edges, K = 2, 64 features), in turn in one process; both give the
same values (asserted).

    python -m bench.aggregate [--runs 7] [--calls 200] [--threads 2]
"""

from __future__ import annotations

import json
import os
import statistics
import time
from typing import Callable

import torch
from torch import Tensor

from bench.args import arguments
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
    assert torch.allclose(outputs[0], outputs[1], atol=1e-5), "sgmorph's gather and aggregate differ"
    grad = torch.randn_like(outputs[0])
    rates: dict[str, dict[str, list[float]]] = {name: {"forward": [], "forward_backward": []} for name in variants}
    for _ in range(args.runs):
        for name, fns in variants.items():
            for part, call in (("forward", lambda: message_round(*fns, h.detach(), s.src, s.dst)),
                               ("forward_backward", lambda: torch.autograd.grad(
                                   message_round(*fns, h, s.src, s.dst), h, grad))):
                call()  # warm-up
                start = time.perf_counter()
                for _ in range(args.calls):
                    call()
                rates[name][part].append(args.calls / (time.perf_counter() - start))
    median = {name: {part: statistics.median(v) for part, v in parts.items()} for name, parts in rates.items()}
    print(json.dumps({
        "threads": args.threads, "load_average": os.getloadavg()[0], "nodes": s.num_nodes, "edges": int(s.src.shape[0]),
        "calls_per_s": {name: {part: round(v, 1) for part, v in parts.items()} for name, parts in median.items()},
        "ratio_to_node_dimension": {part: round(median["sgmorph"][part] / median["node dimension"][part], 2)
                                    for part in ("forward", "forward_backward")},
    }, indent=2))


if __name__ == "__main__":
    main()
