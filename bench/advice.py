"""Advice worth following: the lever table's stores and rows, and the labelled-design benchmark's rows.

    python -m bench.advice store --out out/advice/s0 --seed 0 [--designs-per-graph 4] [--episodes 32]

`store` collects a store of random designs of every HalfCheetah graph, each trained from
scratch by `collect --policy sac` (the experience a lab has before it asks for advice):
`--episodes` episodes per graph spread evenly over `--designs-per-graph` designs, 150 steps
each, 32 SAC updates after each episode. Then, with the sgmorph commands themselves:

    sgmorph train-generalist --env halfcheetah --iterations 3000 --seed 0 --store out/advice/s0
    sgmorph propose --env halfcheetah --top 7 --seed 0 --store out/advice/s0 --json
    sgmorph verify --controls 2 --controls-from uniform --seeds 0 --store out/advice/s0 --json

    python -m bench.advice rank --bench out/advice-bench/b10 [--model ID] [scoring flags]

`rank` scores every labelled design of a benchmark store (bench/labelled.py) with its
generalist, as `sgmorph score` does, and prints, pooled over graphs (each graph weighs the
same: all have the same number of labelled designs), the within-graph Kendall τ-b and
Spearman ρ of the score against the evaluation return, and against the early (first 40
steps) and late (after step 100) returns of the evaluation episodes, with 95 % intervals from
resampling the designs within each graph; and the top-1 regret, the best evaluation return of a
graph less that of the design the score ranks first, averaged over graphs.

`table` pools the `verify --json` outputs of one setting on several stores into a row of the
lever table (docs/advisor.md), per arm of controls: wins, the win rate's interval, the
Wilcoxon p-value and the median difference's interval, all by proposal (sgmorph.design.stats),
the ratio; and Kendall's τ-b within each (store, graph) group, pooled, with its interval:

    python -m bench.advice table s0-default.json s1-default.json s2-default.json

`versus` compares two advisors checked on the same stores with the same controls: per arm, the
mean over (store, graph) groups of the first's win rate less the second's, with its interval
from resampling groups:

    python -m bench.advice versus --first b20-auto.json b21-auto.json --second b20-q.json b21-q.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from bench.ranking import group_mean_interval, ranking_row
from sgmorph.collect import collect
from sgmorph.design.advisor import SearchSettings, score_designs
from sgmorph.design.stats import compare_by_proposal, tie_half, within_graph_agreement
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


def bench_labels(bench: Path, kinds: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """A benchmark store's labelled designs (of `kinds` only, when given), grouped by graph, each
    with its group "<bench>/<graph>"."""
    labels = json.loads((bench / "labels.json").read_text())["labels"]
    chosen = [{**r, "group": f"{bench.name}/{r['morphology']}"} for r in labels if not kinds or r["kind"] in kinds]
    order = list(dict.fromkeys(r["morphology"] for r in chosen))
    return sorted(chosen, key=lambda r: order.index(r["morphology"]))


def bench_scores(bench: Path, model: str | None, settings: SearchSettings, kinds: Sequence[str] | None,
                 store_name: str = "store") -> tuple[list[dict[str, Any]], list[float], str]:
    """bench_labels, the score of each by the store's generalist (its latest, or `model`) as
    `sgmorph score` gives it, and the model's id."""
    rows = bench_labels(bench, kinds)
    store = Store(bench / store_name)
    scores, model_id = [], model
    for graph in dict.fromkeys(r["morphology"] for r in rows):
        mine = [r for r in rows if r["morphology"] == graph]
        scored = score_designs(store, mine[0]["family"], graph, [np.asarray(r["design"]) for r in mine],
                               model_id=model, settings=settings)
        scores += [float(s["score"]) for s in scored]
        model_id = str(scored[0]["model"])
    return rows, scores, str(model_id)


def rank(benches: Sequence[Path], models: Sequence[str | None], settings: SearchSettings,
         kinds: Sequence[str] | None, store_name: str = "store") -> dict[str, Any]:
    """The ranking row (bench.ranking) of the benchmark stores' generalists, pooled over the
    stores' graphs."""
    labels, scores, used = [], [], []
    for bench, model in zip(benches, models):
        rows, values, model_id = bench_scores(bench, model, settings, kinds, store_name)
        labels += rows
        scores += values
        used.append(model_id)
    return {"benches": [str(b) for b in benches], "models": used, "settings": settings.to_json(),
            "kinds": list(kinds or []), **ranking_row(labels, scores)}


def learned(benches: Sequence[Path], models: Sequence[str | None], settings: SearchSettings, advisor: str,
            n_labels: int, label_field: str = "achieved", seed: int = 0) -> dict[str, Any]:
    """The ranking row of a learned advisor (sgmorph.design.gp.held_out_scores) on the benchmark
    stores: each labelled design scored by `advisor` fitted on `n_labels` other labels of its
    graph (never its own; their `label_field` as the label), the generalist's score as the
    hybrid's prior mean and as q's score."""
    from sgmorph.design.gp import held_out_scores
    from sgmorph.morphology import load_family

    family = load_family("halfcheetah")
    labels, scores = [], []
    for bench, model in zip(benches, models):
        if advisor == "gp":  # the GP alone reads no generalist
            rows = bench_labels(bench)
            critic = np.zeros(len(rows))
        else:
            rows, values, _ = bench_scores(bench, model, settings, None)
            critic = np.asarray(values)
        for graph in dict.fromkeys(r["morphology"] for r in rows):
            idx = [i for i, r in enumerate(rows) if r["morphology"] == graph]
            space = family.morphology(graph).design_space
            unit = space.normalise(np.array([rows[i]["design"] for i in idx]))
            value = np.array([rows[i][label_field] for i in idx])
            own = critic[idx]
            scores += list(held_out_scores(advisor, unit, value, n_labels, seed, score_fn=lambda _u, c=own: c))
            labels += [rows[i] for i in idx]
    return {"benches": [str(b) for b in benches], "advisor": advisor, "labels_per_graph": n_labels,
            "label": label_field, "settings": settings.to_json(), **ranking_row(labels, scores)}


def group_win_rates(result: dict[str, Any], arm: str, store: int) -> dict[tuple[int, str], float]:
    """Per (store, graph) of a verify --json output: the share of the graph's `arm` controls and
    seeds that its proposal beats (a tie half); a graph with several proposals averages them."""
    rows = result["designs"]
    achieved = {(r["pair"], r["seed"]): r["achieved"] for r in rows if r["arm"] == "proposed"}
    wins: dict[tuple[int, str], list[float]] = {}
    for r in rows:
        if r["arm"] == "control" and r["source"] == arm:
            share = tie_half([achieved[(r["pair"], r["seed"])]], [r["achieved"]])[0]
            wins.setdefault((store, r["morphology"]), []).append(float(share))
    return {group: float(np.mean(w)) for group, w in wins.items()}


def versus(first: Sequence[dict[str, Any]], second: Sequence[dict[str, Any]], seed: int = 0,
           n_resamples: int = 10_000) -> dict[str, Any]:
    """Two advisors' checks of the same stores (verify --json, one per store, in the same order,
    with the same controls): per arm, the mean over (store, graph) groups of the first's win
    rate less the second's, with a 95 % percentile interval from resampling the groups, and in
    how many groups each is ahead."""
    out: dict[str, Any] = {}
    for arm in first[0]["controls_from"]:
        a = {g: w for k, r in enumerate(first) for g, w in group_win_rates(r, arm, k).items()}
        b = {g: w for k, r in enumerate(second) for g, w in group_win_rates(r, arm, k).items()}
        if set(a) != set(b):
            raise SystemExit(f"{arm}: the two checks have different (store, graph) groups")
        difference = np.array([a[g] - b[g] for g in sorted(a)])
        out[arm] = {"groups": len(difference), "mean_difference": float(difference.mean()),
                    "interval": group_mean_interval(difference, seed, n_resamples),
                    "first_ahead": int((difference > 0).sum()), "second_ahead": int((difference < 0).sum())}
    return out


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
    r.add_argument("--bench", type=Path, action="append", required=True,
                   help="a benchmark folder of bench.labelled (store/ and labels.json); repeat to pool stores")
    r.add_argument("--model", action="append", default=None, help="the generalist of each --bench (default: its latest)")
    r.add_argument("--store-name", default="store", help="the store folder inside each --bench (a lever's copy)")
    r.add_argument("--states", default="start")
    r.add_argument("--start-states", type=int, default=32)
    r.add_argument("--twin", default="min")
    r.add_argument("--head", default="q", choices=["q", "mc"], help="score by the critic or by the design head")
    r.add_argument("--gap-penalty", type=float, default=0.0)
    r.add_argument("--kinds", default="", help="comma list of label kinds to rank (stored, uniform, near-data); all by default")
    r.add_argument("--out", type=Path, default=None, help="also write the row here as JSON")
    lr = sub.add_parser("learned")
    lr.add_argument("--bench", type=Path, action="append", required=True)
    lr.add_argument("--advisor", required=True, choices=["q", "gp", "hybrid", "auto"])
    lr.add_argument("--labels", default="2,4,8,11", help="labels per graph the advisor is fitted on (held out)")
    lr.add_argument("--label", default="achieved", choices=["achieved", "train_best_return"],
                    help="what a label is: the evaluation return, or the best training return")
    lr.add_argument("--out", type=Path, default=None)
    t = sub.add_parser("table")
    t.add_argument("results", type=Path, nargs="+", help="verify --json outputs of one setting, one per store")
    v = sub.add_parser("versus")
    v.add_argument("--first", type=Path, nargs="+", required=True, help="verify --json outputs, one per store")
    v.add_argument("--second", type=Path, nargs="+", required=True, help="the other advisor's, stores in the same order")
    args = parser.parse_args()
    if args.what == "rank":
        torch.set_num_threads(1)
        settings = SearchSettings(states=args.states, start_states=args.start_states, twin=args.twin,
                                  head=args.head, gap_penalty=args.gap_penalty)
        models = args.model or [None] * len(args.bench)
        if len(models) != len(args.bench):
            parser.error("give one --model per --bench, or none")
        row = rank(args.bench, models, settings, [k for k in args.kinds.split(",") if k], args.store_name)
        text = json.dumps(row, indent=1)
        if args.out is not None:
            write_text_atomic(args.out, text)
        print(text)
    elif args.what == "learned":
        torch.set_num_threads(1)
        rows = [learned(args.bench, [None] * len(args.bench), SearchSettings(), args.advisor, int(n), args.label)
                for n in args.labels.split(",")]
        text = json.dumps(rows, indent=1)
        if args.out is not None:
            write_text_atomic(args.out, text)
        print(text)
    elif args.what == "versus":
        if len(args.first) != len(args.second):
            parser.error("give --first and --second one output per store each")
        print(json.dumps(versus([json.loads(p.read_text()) for p in args.first],
                                [json.loads(p.read_text()) for p in args.second]), indent=1))
    elif args.what == "table":
        print(json.dumps(pooled_row([json.loads(p.read_text()) for p in args.results]), indent=1))
    elif args.what == "store":
        build_store(args.out, args.seed, args.designs_per_graph, args.episodes, args.graphs)
        print(json.dumps({"store": str(args.out), "seed": args.seed, "designs_per_graph": args.designs_per_graph}))


if __name__ == "__main__":
    main()
