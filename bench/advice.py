"""Advice worth following: the store a lever table is measured on, built the way a lab would.

    python -m bench.advice store --out out/advice/s0 --seed 0 [--designs-per-graph 4] [--episodes 32]

`store` collects a store of random designs of every HalfCheetah graph, each trained from
scratch by `collect --policy sac` (the experience a lab has before it asks for advice):
`--episodes` episodes per graph spread evenly over `--designs-per-graph` designs, 150 steps
each, 32 SAC updates after each episode. Then, with the sgmorph commands themselves:

    sgmorph train-generalist --env halfcheetah --iterations 3000 --seed 0 --store out/advice/s0
    sgmorph propose --env halfcheetah --top 7 --seed 0 --store out/advice/s0 --json
    sgmorph verify --controls 2 --controls-from uniform --seeds 0 --store out/advice/s0 --json

`table` pools the `verify --json` outputs of one setting on several stores into a row of the
lever table (docs/advisor.md): wins and the Wilson interval, the Wilcoxon p-value and the
ratio over all pairs, and ρ within each (store, graph) group with its bootstrap interval:

    python -m bench.advice table s0-default.json s1-default.json s2-default.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from sgmorph.collect import collect
from sgmorph.design.stats import (bootstrap_interval, paired_p_value, rank_correlation, win_rate_interval,
                                  within_graph_correlation)
from sgmorph.config import LearningConfig
from sgmorph.morphology import load_family
from sgmorph.rl.specialist_policy import specialist_policy
from sgmorph.store import Store

MAX_STEPS = 150
TRAIN_ITERS = 32


def build_store(out: Path, seed: int, designs_per_graph: int, episodes: int, graphs: int) -> None:
    """Random designs of each graph (seeded by (seed, graph, k)), each trained from scratch."""
    torch.set_num_threads(1)
    family = load_family("halfcheetah")
    store = Store(out)
    per_design = max(1, episodes // designs_per_graph)
    config = LearningConfig.from_dict({"sac": {"train_iters": TRAIN_ITERS}})
    pool = family.morphologies[:graphs] if graphs else family.morphologies
    for g, morphology in enumerate(pool):
        for k in range(designs_per_graph):
            design = morphology.design_space.sample(seed=np.random.default_rng([seed, g, k]))
            run_seed = (seed * 100 + g) * 100 + k
            policy = specialist_policy(store, morphology, design, config, seed=run_seed)
            t0 = time.time()
            result = collect(store, morphology, design, per_design, policy, seed=run_seed * 1000,
                             flush_every=per_design, max_steps=MAX_STEPS)
            print(f"{morphology.id} design {k}: mean return {result['mean_return']:.3f} "
                  f"({time.time() - t0:.0f} s)", flush=True)


def pooled_row(results: list[dict]) -> dict:
    """One lever-table row from the verify results of one setting on several stores."""
    proposed, controls, groups, scores, achieved = [], [], [], [], []
    for k, result in enumerate(results):
        rows = result["designs"]
        own = {(d["pair"], d["seed"]): d["achieved"] for d in rows if d["arm"] == "proposed"}
        for d in rows:
            if d["arm"] == "control":
                proposed.append(own[(d["pair"], d["seed"])])
                controls.append(d["achieved"])
        per_design: dict[tuple, list[dict]] = {}
        for d in rows:
            per_design.setdefault((d["arm"], d["pair"], tuple(d["design"])), []).append(d)
        for ds in per_design.values():
            groups.append(f"{k}/{ds[0]['morphology']}")
            scores.append(ds[0]["score"])
            achieved.append(float(np.mean([d["achieved"] for d in ds])))
    wins = int(np.sum(np.asarray(proposed) > np.asarray(controls)))
    interval = win_rate_interval(wins, len(proposed))
    within = bootstrap_interval(groups, scores, achieved, within_graph_correlation)
    return {"stores": len(results), "pairs": len(proposed), "wins": wins, "win_rate": wins / len(proposed),
            "win_rate_interval": [interval.low, interval.high], "p_value": paired_p_value(proposed, controls),
            "proposed_mean": float(np.mean(proposed)), "control_mean": float(np.mean(controls)),
            "ratio": float(np.mean(proposed) / np.mean(controls)),
            "spearman": rank_correlation(scores, achieved),
            "spearman_within_graph": within_graph_correlation(groups, scores, achieved),
            "spearman_within_graph_interval": [within.low, within.high]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    s = sub.add_parser("store")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--designs-per-graph", type=int, default=4)
    s.add_argument("--episodes", type=int, default=32, help="episodes per graph")
    s.add_argument("--graphs", type=int, default=0, help="the first N graphs (0: all)")
    t = sub.add_parser("table")
    t.add_argument("results", type=Path, nargs="+", help="verify --json outputs of one setting, one per store")
    args = parser.parse_args()
    if args.what == "table":
        print(json.dumps(pooled_row([json.loads(p.read_text()) for p in args.results]), indent=1))
    elif args.what == "store":
        build_store(args.out, args.seed, args.designs_per_graph, args.episodes, args.graphs)
        print(json.dumps({"store": str(args.out), "seed": args.seed, "designs_per_graph": args.designs_per_graph}))


if __name__ == "__main__":
    main()
