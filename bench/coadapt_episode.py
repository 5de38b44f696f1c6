"""Per-episode cost of co-adaptation at paper scale: one 600-step episode of the specialist
on HalfCheetah hc6 (6 DoF), 1,000 specialist (MLP SAC) updates and 100 generalist
(Graph-SAC) updates on batches of 128 transitions from 5 (G, ξ) (hc2, hc3b, hc4, hc5f, hc6),
through the same code the coadapt loop runs (run_episode, SpecialistPolicy.observe,
GeneralistLearner.refresh/train). Target: ≤ 12 s per episode. It also prints the
float32 ceiling: the GFLOP of the episode's updates divided by this host's float32 product
rate, i.e. the least time any float32 implementation of them could take here, and the time
of the updates' own matrix products replayed alone (this implementation with no other work).

    python -m bench.coadapt_episode [--runs 3] [--threads 1] [--mlp-iters 1000] [--gnn-iters 100]
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time

import torch

from bench.args import arguments
from bench.update_rates import gflop_per_call, peak_matmul_gflops, products_only_rate
from sgmorph.coadapt.learner import GeneralistLearner
from sgmorph.coadapt.loop import learning_config
from sgmorph.coadapt.scales import SCALES
from sgmorph.collect import RandomPolicy, collect, run_episode
from sgmorph.morphology import get_morphology
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.sim import MorphEnv
from sgmorph.store import Store

MORPHOLOGIES = ("hc2", "hc3b", "hc4", "hc5f", "hc6")


def main() -> None:
    args = arguments(__doc__, runs=3, threads=1, mlp_iters=1000, gnn_iters=100)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    config = learning_config(SCALES["paper"])
    with tempfile.TemporaryDirectory() as root:
        store = Store(root)
        for k, mid in enumerate(MORPHOLOGIES):  # one 600-step episode per graph fills the generalist's replay
            m = get_morphology("halfcheetah", mid)
            collect(store, m, m.design_space.sample(seed=k), 1, RandomPolicy(m.dof, k), seed=k, max_steps=600)
        learner = GeneralistLearner(store, "halfcheetah", config, "bench", 0)
        learner.restore()
        hc6 = get_morphology("halfcheetah", "hc6")
        design = hc6.design_space.sample(seed=4)
        key = learner.refresh(hc6, design)
        policy = SpecialistPolicy(Specialist(5 + 2 * hc6.dof, hc6.dof, config.sac), args.mlp_iters, seed=0)
        env = MorphEnv(hc6, design, max_steps=600)
        learner.train(5, key, 1)  # warm-up
        runs = []
        for r in range(args.runs):
            t0 = time.perf_counter()
            episode = run_episode(env, policy, seed=100 + r)
            t1 = time.perf_counter()
            policy.observe(episode)
            t2 = time.perf_counter()
            learner.train(args.gnn_iters, key, 1)
            t3 = time.perf_counter()
            runs.append({"episode_s": t1 - t0, "steps": len(episode), "mlp_s": t2 - t1, "gnn_s": t3 - t2, "total_s": t3 - t0})
        env.close()
        mlp_update, gnn_update = (lambda: policy.train(1)), (lambda: learner.train(1, key, 1))
        gflop = args.mlp_iters * gflop_per_call(mlp_update) + args.gnn_iters * gflop_per_call(gnn_update)
        products_s = args.mlp_iters / products_only_rate(mlp_update) + args.gnn_iters / products_only_rate(gnn_update)
    peak = peak_matmul_gflops()
    med = {k: statistics.median(r[k] for r in runs) for k in ("episode_s", "mlp_s", "gnn_s", "total_s")}
    ceiling = {"gflop_per_episode": round(gflop, 1), "peak_gflops": round(peak, 1), "min_training_s": round(gflop / peak, 1),
               "products_only_training_s": round(products_s, 1)}
    print(json.dumps({"threads": args.threads, "mlp_iters": args.mlp_iters, "gnn_iters": args.gnn_iters,
                      "cpus": os.cpu_count(), "runs": runs, "median": med, "float32_ceiling": ceiling}, indent=2))


if __name__ == "__main__":
    main()
