"""Advice worth following: the lever table's stores and rows, and the labelled-design benchmark's rows.

    python -m bench.advice rank --bench out/advice-bench/b10 [--model ID] [scoring flags]

    python -m bench.advice store --out out/advice/s0 --seed 0 [--designs-per-graph 4] [--episodes 32]

`store` collects a store of random designs of every HalfCheetah graph, each trained from
scratch by `collect --policy sac` (the experience a lab has before it asks for advice):
`--episodes` episodes per graph spread evenly over `--designs-per-graph` designs, 150 steps
each, 32 SAC updates after each episode. Then, with the sgmorph commands themselves:

    sgmorph train-generalist --env halfcheetah --iterations 3000 --seed 0 --store out/advice/s0
    sgmorph propose --env halfcheetah --top 7 --seed 0 --store out/advice/s0 --json
    sgmorph verify --controls 2 --seeds 0 --store out/advice/s0 --json

`rank` scores every labelled design of a benchmark store (bench/labelled.py) with its
generalist, as `sgmorph score` does, and prints, pooled over graphs (each graph weighs the
same: all have the same number of labelled designs), the within-graph Kendall τ-b and
Spearman ρ of the score against the evaluation return, and against the early (first 40
steps) and late (after step 100) returns of the evaluation episodes, with 95 % intervals from
resampling the designs within each graph; and the top-1 regret, the best evaluation return of a
graph less that of the design the score ranks first, averaged over graphs.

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
from typing import Any, Sequence

import numpy as np
import torch

from bench.ranking import ranking_row
from sgmorph.collect import collect
from sgmorph.design.advisor import SearchSettings, score_designs
from sgmorph.design.stats import (bootstrap_interval, paired_p_value, rank_correlation, win_rate_interval,
                                  within_graph_correlation)
from sgmorph.config import LearningConfig
from sgmorph.morphology import load_family
from sgmorph.rl.specialist_policy import specialist_policy
from sgmorph.outputs import write_text_atomic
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


def rank(bench: Path, model: str | None, settings: SearchSettings, kinds: Sequence[str] | None) -> dict[str, Any]:
    """The ranking row of a benchmark store's generalist (its latest, or `model`) over the
    labelled designs (of `kinds` only, when given)."""
    labels = json.loads((bench / "labels.json").read_text())["labels"]
    if kinds:
        labels = [r for r in labels if r["kind"] in kinds]
    store = Store(bench / "store")
    scores: list[float] = []
    by_graph: dict[str, list[dict]] = {}
    for r in labels:
        by_graph.setdefault(r["morphology"], []).append(r)
    ordered = [r for graph in by_graph.values() for r in graph]
    model_id = model
    for graph, rows in by_graph.items():
        scored = score_designs(store, rows[0]["family"], graph, [np.asarray(r["design"]) for r in rows],
                               model_id=model, settings=settings)
        scores += [float(s["score"]) for s in scored]
        model_id = scored[0]["model"]
    return {"bench": str(bench), "model": model_id, "settings": settings.to_json(), "kinds": list(kinds or []),
            **ranking_row(ordered, scores)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    s = sub.add_parser("store")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--designs-per-graph", type=int, default=4)
    s.add_argument("--episodes", type=int, default=32, help="episodes per graph")
    s.add_argument("--graphs", type=int, default=0, help="the first N graphs (0: all)")
    r = sub.add_parser("rank")
    r.add_argument("--bench", type=Path, required=True, help="a benchmark folder of bench.labelled (store/ and labels.json)")
    r.add_argument("--model", default=None)
    r.add_argument("--states", default="start")
    r.add_argument("--start-states", type=int, default=32)
    r.add_argument("--twin", default="min")
    r.add_argument("--gap-penalty", type=float, default=0.0)
    r.add_argument("--kinds", default="", help="comma list of label kinds to rank (stored, uniform, near-data); all by default")
    r.add_argument("--out", type=Path, default=None, help="also write the row here as JSON")
    t = sub.add_parser("table")
    t.add_argument("results", type=Path, nargs="+", help="verify --json outputs of one setting, one per store")
    args = parser.parse_args()
    if args.what == "rank":
        torch.set_num_threads(1)
        settings = SearchSettings(states=args.states, start_states=args.start_states, twin=args.twin,
                                  gap_penalty=args.gap_penalty)
        row = rank(args.bench, args.model, settings, [k for k in args.kinds.split(",") if k])
        text = json.dumps(row, indent=1)
        if args.out is not None:
            write_text_atomic(args.out, text)
        print(text)
    elif args.what == "table":
        print(json.dumps(pooled_row([json.loads(p.read_text()) for p in args.results]), indent=1))
    elif args.what == "store":
        build_store(args.out, args.seed, args.designs_per_graph, args.episodes, args.graphs)
        print(json.dumps({"store": str(args.out), "seed": args.seed, "designs_per_graph": args.designs_per_graph}))


if __name__ == "__main__":
    main()
