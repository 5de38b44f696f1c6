"""Graph-SAC update speed: 640 transitions (128 from each of 5 graphs of 2-6 nodes, HalfCheetah
hc2, hc3b, hc4, hc5f, hc6) with the paper's sizes, sgmorph's Generalist (float32 and bfloat16)
against a plain reference measured in the same run, interleaved update by update
(bench.update_rates.interleaved_rates), batch sampling included.

The reference is what PyTorch Geometric-style code does, written with care: all graphs of the
batch as one flat node tensor (the batch's own src/dst/edge-feature tensors), sum aggregation
with index_add, nn.Linear on concatenated inputs in every round, torch.tanh, a mean over each
transition's nodes by index_add; twin Q networks; one Adam per network (actor, twin critic); a
critic step, then an actor step with the critics frozen; one foreach Polyak update.

    python -m bench.graph_sac_update [--runs 5] [--updates 20] [--threads 2] [--precisions float32,bfloat16]

Time to a converged critic (`--converge`): `train_generalist` (what `sgmorph train-generalist`
runs) on a store of the 7 halfcheetah graphs (synthetic episodes, 2 designs each), timed
over `--converge-updates` updates after 3 untimed ones, and the time it takes to make the
updates after which the critic reaches 95 % of its fixed point (updates_to_converge) at the
paper's τ = 0.01 and at τ = 0.05, γ = 0.975. `--converge-updates 11832` is the full run at τ = 0.01.

    python -m bench.graph_sac_update --converge [--converge-updates 30] [--threads 1]

`--profile`: the top 10 operators (self CPU time) of `--updates` float32 sgmorph updates
under torch.profiler, after 3 untimed ones.

`--products`: the matrix products of one float32 update of sgmorph and of the reference, by
kind (operation, operand shapes and strides), each kind timed alone on warm operands
(bench.update_rates.product_times): milliseconds per update and GFLOP/s, the slowest 15 of each.
"""

from __future__ import annotations

import json
import os
import random
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Callable

import torch
from torch import nn

from bench.args import arguments
from bench.store_common import episodes
from bench.update_rates import compare, plain_adam, plain_steps, plain_tanh_gaussian, product_times
from sgmorph.config import PRECISIONS, GraphSACConfig, LearningConfig
from sgmorph.design.trust import updates_to_converge
from sgmorph.morphology import load_family
from sgmorph.nn.gnn import MessagePassing
from sgmorph.nn.graph_batch import design_features
from sgmorph.nn.mlp import MLP
from sgmorph.nn.precision import resolve_precision
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import Bucket, GraphReplay, GraphTransitions
from sgmorph.rl.training import train_generalist
from sgmorph.store import Store

MORPHOLOGIES = ("hc2", "hc3b", "hc4", "hc5f", "hc6")


class PlainGNN(nn.Module):
    """Message passing over a flat batch of graphs: m = tanh(W [h_src, e]), m̂ = Σ_{edges into i} m,
    h' = tanh(W [x, m̂, h]) for `rounds` rounds from h = 0, then an output MLP on h."""

    def __init__(self, in_dim: int, edge_dim: int, out_dim: int, hidden: int = 64, rounds: int = 4) -> None:
        super().__init__()
        self.rounds, self.hidden = rounds, hidden
        self.process = nn.Linear(in_dim + 2 * hidden, hidden)
        self.message = nn.Linear(hidden + edge_dim, hidden)
        self.output = nn.Sequential(nn.Linear(hidden, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, out_dim))

    def forward(self, x: torch.Tensor, src: torch.Tensor, dst: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        h = x.new_zeros(x.shape[0], self.hidden)
        for _ in range(self.rounds):
            m = torch.tanh(self.message(torch.cat([h[src], edge_attr], -1)))
            aggregated = x.new_zeros(x.shape[0], self.hidden).index_add_(0, dst, m)
            h = torch.tanh(self.process(torch.cat([x, aggregated, h], -1)))
        return self.output(h)


def plain_copy(gnn: MessagePassing, output: MLP, k: int | None = None) -> PlainGNN:
    """A PlainGNN computing what sgmorph's message passing and output net compute (twin k of
    stacked ones): the same weights, laid out as nn.Linear layers on concatenated inputs."""
    def weight(layer: nn.Module) -> torch.Tensor:
        return layer.weight if k is None else layer.weight[k]

    def bias(layer: nn.Module) -> torch.Tensor:
        return layer.bias if k is None else layer.bias[k]

    p, m = gnn.processing, gnn.message
    plain = PlainGNN(p.input.in_features, m.edge.in_features, output.layers[-1].out_features,
                     gnn.hidden_state, gnn.rounds)
    with torch.no_grad():
        plain.process.weight.copy_(torch.cat([weight(p.input), weight(p.message), weight(p.state)], dim=1))
        plain.process.bias.copy_(bias(p.input))
        plain.message.weight.copy_(torch.cat([weight(m.state), weight(m.edge)], dim=1))
        plain.message.bias.copy_(bias(m.edge))
        for layer, ours in zip(plain.output[::2], output.layers):
            layer.weight.copy_(weight(ours))
            layer.bias.copy_(bias(ours))
    return plain


class PlainTwinGraphQ(nn.Module):
    """Two independent graph Q networks on [x, a] per node."""

    def __init__(self, in_dim: int, edge_dim: int) -> None:
        super().__init__()
        self.q1, self.q2 = PlainGNN(in_dim + 1, edge_dim, 1), PlainGNN(in_dim + 1, edge_dim, 1)

    def forward(self, x: torch.Tensor, action: torch.Tensor, *graph: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        xa = torch.cat([x, action.unsqueeze(-1)], -1)
        return self.q1(xa, *graph).squeeze(-1), self.q2(xa, *graph).squeeze(-1)


def node_inputs(t: GraphTransitions) -> tuple[torch.Tensor, torch.Tensor]:
    """Node inputs of s and s', with the batch's fixed node features where it has them."""
    node_attr = getattr(t.batch.structure, "node_attr", None)
    if node_attr is None:
        return t.batch.x, t.next_x
    return torch.cat([t.batch.x, node_attr], -1), torch.cat([t.next_x, node_attr], -1)


def plain_graph_sac(sample: GraphTransitions) -> Callable[[GraphTransitions], None]:
    """One Graph-SAC update (node-level losses of Eqs. GNN::value and GNN::policy): critic step,
    actor step through the frozen critics, foreach Polyak. Input widths are read from `sample`."""
    in_dim, edge_dim = node_inputs(sample)[0].shape[-1], sample.batch.structure.edge_attr.shape[-1]
    actor, critic, target = PlainGNN(in_dim, edge_dim, 2), PlainTwinGraphQ(in_dim, edge_dim), PlainTwinGraphQ(in_dim, edge_dim)
    target.load_state_dict(critic.state_dict())
    target.requires_grad_(False)
    critic_params, target_params = list(critic.parameters()), list(target.parameters())
    q_opt, a_opt = plain_adam(critic_params, 5e-4), plain_adam(actor.parameters(), 5e-4)
    alpha, gamma, tau = 0.01, 0.975, 0.01

    def policy(x: torch.Tensor, *graph: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = actor(x, *graph).unbind(-1)
        return plain_tanh_gaussian(mean, log_std.clamp(-20, 2))

    def update(t: GraphTransitions) -> None:
        s = t.batch.structure
        graph, owner = (s.src, s.dst, s.edge_attr), s.graph_of_node
        nodes_per_transition = torch.bincount(owner).float()

        def node_mean(v: torch.Tensor) -> torch.Tensor:
            return v.new_zeros(nodes_per_transition.shape[0]).index_add_(0, owner, v) / nodes_per_transition

        x, next_x = node_inputs(t)
        with torch.no_grad():
            next_action, next_log_prob = policy(next_x, *graph)
            next_q = torch.min(*(node_mean(q) for q in target(next_x, next_action, *graph)))
            y = t.reward[owner] + gamma * (1 - t.terminated[owner]) * (next_q[owner] - alpha * next_log_prob)
        q_loss = sum(node_mean((q - y).square()).mean() for q in critic(x, t.action, *graph))

        def actor_loss() -> torch.Tensor:
            action, log_prob = policy(x, *graph)
            q_pi = torch.min(*(node_mean(q) for q in critic(x, action, *graph)))
            return (alpha * node_mean(log_prob) - q_pi).mean()

        plain_steps(critic, q_loss, q_opt, actor_loss, a_opt, target_params, critic_params, tau)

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


def converge(updates: int) -> dict[str, object]:
    """Seconds per train-generalist update on 7 graphs, and the time to a converged critic."""
    family = load_family("halfcheetah")
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(Path(tmp))
        for k, morph in enumerate(family.morphologies):
            for d in range(2):
                store.write_episodes(morph, morph.design_space.sample(seed=d), episodes(morph, 4, 100, 10 * k + d))
        stamps: list[float] = []
        config = LearningConfig()
        load = [os.getloadavg()[0]]
        train_generalist(store, "halfcheetah", config, iterations=updates + 3, seed=0,
                         progress=lambda it, _: stamps.append(time.perf_counter()))
        load.append(os.getloadavg()[0])
    per_update = (stamps[-1] - stamps[2]) / updates
    gamma = config.graph_sac.gamma
    targets = {f"tau {tau:g}": updates_to_converge(tau, gamma) for tau in (config.graph_sac.tau, 0.05)}
    return {"graphs": len(family.morphologies), "timed_updates": updates, "threads": torch.get_num_threads(),
            "load_average": load, "seconds_per_update": round(per_update, 4),
            "updates_to_95_percent": targets,
            "minutes_to_95_percent": {k: round(n * per_update / 60, 1) for k, n in targets.items()}}


def products(variants: dict[str, Callable[[], object]], rows: int = 15) -> dict[str, object]:
    """Per variant, after 3 untimed updates: its products' milliseconds per update, each kind at
    its own best rate (their sum), and the slowest `rows` kinds."""
    result: dict[str, object] = {"threads": torch.get_num_threads(), "load_average": round(os.getloadavg()[0], 2)}
    for name, update in variants.items():
        for _ in range(3):
            update()
        kinds = product_times(update)
        result[name] = {"ms_per_update": round(sum(k["ms"] for k in kinds), 1), "kinds": len(kinds),
                        "slowest": kinds[:rows]}
    return result


def profile(updates: int) -> str:
    """torch.profiler's table of the top 10 operators of `updates` float32 Generalist updates."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as profiler

    data, rng = replay(), random.Random(0)
    generalist = Generalist(1, GraphSACConfig(precision="float32"))
    for _ in range(3):
        generalist.update(data.sample(128, 5, rng=rng))
    with profiler(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            generalist.update(data.sample(128, 5, rng=rng))
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10)


def main() -> None:
    args = arguments(__doc__, runs=5, updates=20, threads=2, precisions="float32,bfloat16", converge=False,
                     converge_updates=30, profile=False, products=False)
    unknown = [p for p in args.precisions.split(",") if p not in PRECISIONS]
    if unknown:
        raise SystemExit(f"error: --precisions: {', '.join(unknown)} is not one of {', '.join(PRECISIONS)}")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.converge:
        print(json.dumps(converge(args.converge_updates), indent=2))
        return
    if args.profile:
        print(f"load average {os.getloadavg()[0]:.1f}, {args.threads} threads, {args.updates} updates")
        print(profile(args.updates))
        return
    data, rng = replay(), random.Random(0)
    plain = plain_graph_sac(data.sample(128, 5, rng=rng))
    variants: dict[str, Callable[[], object]] = {"plain": lambda: plain(data.sample(128, 5, rng=rng))}
    for precision in ["float32"] if args.products else args.precisions.split(","):
        generalist = Generalist(1, GraphSACConfig(precision=precision))
        variants[f"sgmorph {resolve_precision(precision)}"] = partial(
            lambda g: g.update(data.sample(128, 5, rng=rng)), generalist)
    if args.products:
        print(json.dumps(products(variants), indent=1))
        return
    compare(variants, args.runs, args.updates, args.threads, warmup=3,
            float32=["sgmorph float32"] if "sgmorph float32" in variants else [])  # absent with --precisions bfloat16


if __name__ == "__main__":
    main()
