"""Graph-SAC update speed: 640 transitions (128 from each of 5 graphs of 2-6 nodes, HalfCheetah
hc2, hc3b, hc4, hc5f, hc6) with the paper's sizes, sgmorph's Generalist (float32, bfloat16,
and the default precision with `graph_sac.compile`) against a plain reference measured in the same run, in turn.

The reference is the straightforward implementation: a Python loop over the graphs of the
batch, message passing graph by graph with nn.Linear on concatenated inputs, separate
twin-Q networks, a critic step then an actor step (two backward passes), a Polyak loop.

    python -m bench.graph_sac_update [--runs 5] [--updates 20] [--threads 2]
"""

from __future__ import annotations

import argparse
import random
from functools import partial
from typing import Callable

import torch
from torch import nn

from bench.update_rates import compare, plain_polyak
from sgmorph.config import GraphSACConfig
from sgmorph.morphology import load_family
from sgmorph.nn.graph_batch import design_features
from sgmorph.nn.heads import sample_tanh_gaussian
from sgmorph.nn.precision import resolve_precision
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import Bucket, GraphReplay, GraphTransitions

MORPHOLOGIES = ("hc2", "hc3b", "hc4", "hc5f", "hc6")


class PlainGNN(nn.Module):
    """Message passing on one graph at a time: h' = tanh(W [x, m̂, h]), m = tanh(W [h_src, e])."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 64, rounds: int = 4) -> None:
        super().__init__()
        self.rounds, self.hidden = rounds, hidden
        self.process = nn.Linear(in_dim + 2 * hidden, hidden)
        self.message = nn.Linear(hidden + 1, hidden)
        self.output = nn.Sequential(nn.Linear(hidden, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, out_dim))

    def forward(self, graphs: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]]) -> list[torch.Tensor]:
        outs = []
        for x, src, dst, e in graphs:  # one graph (batched over its transitions) at a time
            h = x.new_zeros(x.shape[0], self.hidden)
            for _ in range(self.rounds):
                m = torch.tanh(self.message(torch.cat([h[src], e], -1)))
                agg = x.new_zeros(x.shape[0], self.hidden).index_add(0, dst, m)
                h = torch.tanh(self.process(torch.cat([x, agg, h], -1)))
            outs.append(self.output(h))
        return outs


def plain_graph_sac(in_dim: int) -> Callable[[GraphTransitions], None]:
    actor, q1, q2 = PlainGNN(in_dim, 2), PlainGNN(in_dim + 1, 1), PlainGNN(in_dim + 1, 1)
    q1t, q2t = PlainGNN(in_dim + 1, 1), PlainGNN(in_dim + 1, 1)
    q1t.load_state_dict(q1.state_dict())
    q2t.load_state_dict(q2.state_dict())
    q_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=5e-4)
    a_opt = torch.optim.Adam(actor.parameters(), lr=5e-4)
    alpha, gamma, tau = 0.01, 0.975, 0.01

    def split(t: GraphTransitions, x: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
        s, out, node, edge = t.batch.structure, [], 0, 0
        for m, n in s.groups:  # per-graph index tensors, rebuilt for every batch
            e = int(((s.src >= node) & (s.src < node + m * n)).sum())
            out.append((x[node:node + m * n], s.src[edge:edge + e] - node, s.dst[edge:edge + e] - node, s.edge_attr[edge:edge + e]))
            node, edge = node + m * n, edge + e
        return out

    def with_action(graphs: list[tuple[torch.Tensor, ...]], action: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
        out, k = [], 0
        for x, src, dst, e in graphs:
            out.append((torch.cat([x, action[k:k + x.shape[0], None]], -1), src, dst, e))
            k += x.shape[0]
        return out

    def node_mean(values: list[torch.Tensor], t: GraphTransitions) -> torch.Tensor:
        return torch.cat([v.reshape(m, n).mean(1) for v, (m, n) in zip(values, t.batch.structure.groups)])

    def update(t: GraphTransitions) -> None:
        s, g1 = t.batch.structure, split(t, t.batch.x)
        g2 = split(t, t.next_x)
        with torch.no_grad():
            out = torch.cat(actor(g2))
            na, nlp = sample_tanh_gaussian(out[:, 0], out[:, 1].clamp(-20, 2))
            gn = with_action(g2, na)
            qn = torch.min(node_mean(q1t(gn), t), node_mean(q2t(gn), t))
            owner = s.graph_of_node
            y = t.reward[owner] + gamma * (1 - t.terminated[owner]) * (qn[owner] - alpha * nlp)
        ga = with_action(g1, t.action)
        per_node = [(torch.cat(q(ga)).squeeze(-1) - y).square() for q in (q1, q2)]
        q_loss = sum(node_mean(list(p.split([m * n for m, n in s.groups])), t).mean() for p in per_node)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        out = torch.cat(actor(g1))
        a, lp = sample_tanh_gaussian(out[:, 0], out[:, 1].clamp(-20, 2))
        gp = with_action(g1, a)
        qp = torch.min(node_mean(q1(gp), t), node_mean(q2(gp), t))
        pi_loss = (alpha * node_mean(list(lp.split([m * n for m, n in s.groups])), t) - qp).mean()
        a_opt.zero_grad()
        pi_loss.backward()
        a_opt.step()
        plain_polyak([*q1.parameters(), *q2.parameters()], [*q1t.parameters(), *q2t.parameters()], tau)

    return update


def replay() -> GraphReplay:
    g = torch.Generator().manual_seed(0)
    family, m, buckets = load_family("halfcheetah"), 5000, []
    for mid in MORPHOLOGIES:
        morph = family.morphology(mid)
        n = morph.dof
        buckets.append(Bucket(mid, morph.graph, design_features(morph.design_space, morph.design_space.sample(seed=0)),
                              torch.randn(m, 5, generator=g), torch.randn(m, n, 2, generator=g),
                              torch.rand(m, n, generator=g) * 2 - 1, torch.randn(m, generator=g),
                              torch.randn(m, 5, generator=g), torch.randn(m, n, 2, generator=g), torch.zeros(m)))
    return GraphReplay(buckets)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    data, rng = replay(), random.Random(0)
    plain = plain_graph_sac(5 + 2 + 1)
    variants: dict[str, Callable[[], object]] = {"plain": lambda: plain(data.sample(128, 5, rng=rng))}
    for precision, compiled in (("float32", False), ("bfloat16", False), ("auto", True)):
        generalist = Generalist(1, GraphSACConfig(precision=precision))
        if compiled:
            generalist.compile()  # compiled during the warm-up
        name = f"sgmorph {resolve_precision(precision)}" + (" compiled" if compiled else "")
        # batch sampling is included in every variant's time
        variants[name] = partial(lambda g: g.update(data.sample(128, 5, rng=rng)), generalist)
    compare(variants, args.runs, args.updates, args.threads, warmup=3, float32=["sgmorph float32"])


if __name__ == "__main__":
    main()
