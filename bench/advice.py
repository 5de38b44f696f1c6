"""Advice worth following: the store a lever table is measured on, built the way a lab would.

    python -m bench.advice store --out out/advice/s0 --seed 0 [--designs-per-graph 4] [--episodes 32]

`store` collects a store of random designs of every HalfCheetah graph, each trained from
scratch by `collect --policy sac` (the experience a lab has before it asks for advice):
`--episodes` episodes per graph spread evenly over `--designs-per-graph` designs, 150 steps
each, 32 SAC updates after each episode. Then, with the sgmorph commands themselves:

    sgmorph train-generalist --env halfcheetah --iterations 3000 --seed 0 --store out/advice/s0
    sgmorph propose --env halfcheetah --top 7 --seed 0 --store out/advice/s0 --json
    sgmorph verify --controls 2 --seeds 0 --store out/advice/s0 --json

`table` pools the `verify --json` outputs of one setting on several stores into a row of the
lever table (docs/advisor.md), per arm of controls: wins, the win rate's interval, the
Wilcoxon p-value and the median difference's interval, all by proposal (sgmorph.design.stats),
the ratio; and Kendall's τ-b within each (store, graph) group, pooled, with its interval:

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
from sgmorph.design.stats import compare_by_proposal, within_graph_agreement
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
    """One lever-table row from the verify results of one setting on several stores: per arm of
    controls, the statistics by proposal (a proposal is (store, pair)); the within-graph rank
    agreement over every distinct scored design of each (store, graph)."""
    pairs: dict[str, list[tuple]] = {}
    designs: dict[tuple, tuple[float, list[float]]] = {}
    for k, result in enumerate(results):
        rows = result["designs"]
        own = {(d["pair"], d["seed"]): d["achieved"] for d in rows if d["arm"] == "proposed"}
        for d in rows:
            if d["arm"] == "control":
                pairs.setdefault(d.get("source", "uniform"), []).append(
                    ((k, d["pair"]), own[(d["pair"], d["seed"])], d["achieved"]))
            if d["score"] is not None:
                designs.setdefault((f"{k}/{d['morphology']}", tuple(d["design"])), (d["score"], []))[1].append(d["achieved"])
    rank = within_graph_agreement([g for g, _ in designs], [s for s, _ in designs.values()],
                                  [float(np.mean(a)) for _, a in designs.values()])
    return {"stores": len(results), "arms": {source: compare_by_proposal(*zip(*arm)).to_json() for source, arm in pairs.items()},
            "rank": rank.to_json()}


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
