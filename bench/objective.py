"""Benchmark: one evaluation of the design objective (Eq. mopt) for 80 designs x 256 start
states on a 6-node graph (halfcheetah hc6), against a plain reference measured in the same run.

Reference: what a careful engineer writes without tricks: under torch.no_grad, all 80 x 256
design x start-state pairs in one forward pass of the generalist's policy and of each twin
critic as its own plain network (bench.graph_sac_update.PlainGNN with the generalist's
weights: nn.Linear on concatenated inputs, torch.tanh, every round's products), the node
mean, the min over the twins and the mean over the start states. Ours: Objective.evaluate
(chunked forward passes, inference mode) in float32 for several chunk sizes, whose values must
agree with the reference's (< 1e-4), and with bfloat16 hidden products at the default chunk
size (its largest deviation from the reference is reported beside the spread of the scores
over the designs). `auto_precision` says which of the two the tool's default precision is on
this host. It also prints the float32 ceiling: the GFLOP of the reference's and
sgmorph's products (FlopCounterMode) and the most any float32 evaluation with sgmorph's
products could gain on the reference here (their GFLOP over the host's best product rate).

    python -m bench.objective [--repeats 3] [--threads 0] [--chunks 1024,2048,8192,16384] [--no-bfloat16]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from bench.args import count, counts
from bench.graph_sac_update import PlainGNN, plain_copy
from bench.update_rates import gflop_per_call, peak_matmul_gflops
from sgmorph.design.objective import DEFAULT_CHUNK, Objective, search_precision
from sgmorph.errors import SgmorphError
from sgmorph.morphology import Morphology, load_family
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.rl.graph_sac import Generalist


def plain_networks(gen: Generalist) -> tuple[PlainGNN, list[PlainGNN]]:
    """The generalist's policy and each twin of its critic as plain networks with its weights
    (bench.graph_sac_update.PlainGNN: nn.Linear on concatenated inputs, torch.tanh)."""
    critic = gen.critic
    return plain_copy(gen.actor.gnn, gen.actor.output), [plain_copy(critic.gnn, critic.output, k) for k in range(critic.k)]


@torch.no_grad()
def reference(policy: PlainGNN, twins: list[PlainGNN], morphology: Morphology, designs: torch.Tensor,
              s0_global: torch.Tensor, s0_nodes: torch.Tensor) -> torch.Tensor:
    """Scores [P]: all P x S pairs in one pass; Q at the mean action, node mean, min over twins, mean over states."""
    p, s, n = designs.shape[0], s0_global.shape[0], morphology.dof
    batch = GraphBatch.from_design_grid(morphology.graph, design_features(morphology.design_space, designs), s0_global, s0_nodes)
    st = batch.structure
    graph = (st.src, st.dst, st.edge_attr)
    mean = policy(torch.cat([batch.x, st.node_attr], -1), *graph)[:, 0]
    x = torch.cat([batch.x, torch.tanh(mean).unsqueeze(-1), st.node_attr], dim=-1)
    q = torch.stack([twin(x, *graph).squeeze(-1) for twin in twins])  # [twins, P * S * N]
    return q.reshape(-1, p, s, n).mean(-1).min(0).values.mean(-1)


def timed(fn) -> tuple[float, object]:
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", type=count, default=80)
    ap.add_argument("--states", type=count, default=256)
    ap.add_argument("--morphology", default="hc6")
    ap.add_argument("--repeats", type=count, default=3)
    ap.add_argument("--chunks", type=counts, default=sorted({1024, 2048, DEFAULT_CHUNK, 8192, 16384}))
    ap.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    ap.add_argument("--no-bfloat16", action="store_true", help="leave out the bfloat16 variant (emulated on AVX2 hosts)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    try:
        m = load_family("halfcheetah").morphology(args.morphology)
    except SgmorphError as exc:
        ap.error(str(exc))
    gen = Generalist(m.design_space.params_per_node)
    policy, twins = plain_networks(gen)
    designs = torch.as_tensor(m.design_space.sample(args.designs, seed=0))
    g = torch.Generator().manual_seed(0)
    s0_global, s0_nodes = torch.randn(args.states, 5, generator=g), torch.randn(args.states, m.dof, 2, generator=g)
    objectives = {f"float32 chunk {c}": Objective(gen, m, s0_global, s0_nodes, c) for c in args.chunks}
    if not args.no_bfloat16:
        objectives[f"bfloat16 chunk {DEFAULT_CHUNK}"] = Objective(gen, m, s0_global, s0_nodes, DEFAULT_CHUNK, "bfloat16")
    times: dict[str, list[float]] = {"reference": []} | {name: [] for name in objectives}
    reference(policy, twins, m, designs, s0_global, s0_nodes)  # warm-up (thread pool, allocator, kernels)
    for obj in objectives.values():
        obj.evaluate(designs[:2])
    bf16_error = 0.0
    for _ in range(args.repeats):  # interleaved, so that load from other processes hits all alike
        t, ref = timed(lambda: reference(policy, twins, m, designs, s0_global, s0_nodes))
        times["reference"].append(t)
        for name, obj in objectives.items():
            t, ours = timed(lambda: obj.evaluate(designs))
            times[name].append(t)
            error = float((torch.as_tensor(ours.score).float() - ref).abs().max())
            if obj.precision == "float32":
                assert error < 1e-4, f"{name}: values differ from the reference by {error}"
            else:
                bf16_error = max(bf16_error, error)
    med = {k: statistics.median(v) for k, v in times.items()}
    peak = peak_matmul_gflops()
    gflop = {"reference": gflop_per_call(lambda: reference(policy, twins, m, designs, s0_global, s0_nodes)),
             "float32": gflop_per_call(lambda: objectives[f"float32 chunk {args.chunks[0]}"].evaluate(designs))}
    result = {
        "designs": args.designs,
        "start_states": args.states,
        "nodes": m.dof,
        "threads": torch.get_num_threads(),
        "load_average": os.getloadavg(),
        "auto_precision": search_precision("auto"),  # what `propose` and `coadapt` run here by default
        "median_s": med,
        "speedup_vs_reference": {k: med["reference"] / v for k, v in med.items() if k != "reference"},
        "bfloat16_max_abs_error": bf16_error,
        "score_std_over_designs": float(ref.std()),
        # Any float32 evaluation with these products takes at least its GFLOP over the host's
        # best product rate: the most it can gain on the reference's median time.
        "float32_ceiling": {"peak_gflops": round(peak, 1), "gflop": {k: round(v, 2) for k, v in gflop.items()},
                            "min_s": round(gflop["float32"] / peak, 3),
                            "max_speedup_vs_reference": round(med["reference"] * peak / gflop["float32"], 2)},
        "all_s": times,
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
