"""Benchmark: one evaluation of the design objective (Eq. mopt) for 80 designs x 256 start
states on a 6-node graph (halfcheetah hc6), against a plain reference measured in the same run.

Reference: all 80 x 256 pairs in one unchunked forward pass with autograd enabled (the
generalist's parameters require gradients, as during training). Ours: Objective.evaluate
(chunked forward passes, inference mode) in float32 for several chunk sizes, and with
bfloat16 autocast at the default chunk size (its largest deviation from the reference is
reported beside the spread of the scores over the designs).

    .venv/bin/python bench/objective.py [--repeats 3] [--chunks 1024,2048,4096,8192,16384]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from sgmorph.design.objective import DEFAULT_CHUNK, Objective, node_averaged_q
from sgmorph.morphology import load_family
from sgmorph.nn.graph_batch import design_features
from sgmorph.rl.graph_sac import Generalist


def reference(gen: Generalist, morphology, designs: torch.Tensor, s0_global, s0_nodes) -> torch.Tensor:
    """All pairs in one forward pass, autograd on: min-twin node-averaged Q, mean over start states."""
    q = node_averaged_q(gen, morphology, design_features(morphology.design_space, designs), s0_global, s0_nodes)
    return q.min(dim=0).values.mean(dim=-1)


def timed(fn) -> tuple[float, object]:
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", type=int, default=80)
    ap.add_argument("--states", type=int, default=256)
    ap.add_argument("--morphology", default="hc6")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunks", default=f"1024,2048,{DEFAULT_CHUNK},8192,16384")
    ap.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    m = load_family("halfcheetah").morphology(args.morphology)
    gen = Generalist(m.design_space.params_per_node)
    designs = torch.as_tensor(m.design_space.sample(args.designs, seed=0))
    g = torch.Generator().manual_seed(0)
    s0_global, s0_nodes = torch.randn(args.states, 5, generator=g), torch.randn(args.states, m.dof, 2, generator=g)
    chunks = [int(c) for c in args.chunks.split(",")]
    objectives = {f"float32 chunk {c}": Objective(gen, m, s0_global, s0_nodes, c) for c in chunks}
    objectives[f"bfloat16 chunk {DEFAULT_CHUNK}"] = Objective(gen, m, s0_global, s0_nodes, DEFAULT_CHUNK, "bfloat16")
    times: dict[str, list[float]] = {"reference": []} | {name: [] for name in objectives}
    for obj in objectives.values():
        obj.evaluate(designs[:2])  # warm-up (thread pool, allocator, oneDNN kernels)
    bf16_error = 0.0
    for _ in range(args.repeats):  # interleaved, so that load from other processes hits all alike
        t, ref = timed(lambda: reference(gen, m, designs, s0_global, s0_nodes))
        times["reference"].append(t)
        for name, obj in objectives.items():
            t, ours = timed(lambda: obj.evaluate(designs))
            times[name].append(t)
            error = float((torch.as_tensor(ours.score).float() - ref.detach()).abs().max())
            if obj.precision == "float32":
                assert error < 1e-4, f"{name}: values differ from the reference by {error}"
            else:
                bf16_error = max(bf16_error, error)
    med = {k: statistics.median(v) for k, v in times.items()}
    result = {
        "designs": args.designs,
        "start_states": args.states,
        "nodes": m.dof,
        "threads": torch.get_num_threads(),
        "load_average": os.getloadavg(),
        "median_s": med,
        "speedup_vs_reference": {k: med["reference"] / v for k, v in med.items() if k != "reference"},
        "bfloat16_max_abs_error": bf16_error,
        "score_std_over_designs": float(ref.detach().std()),
        "all_s": times,
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
