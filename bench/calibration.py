"""Advisory quality: how well o(ξ, G) orders designs by their achieved performance, for each
choice of what the objective averages over (--states) and for generalists trained offline
for several numbers of updates.

The store is a `random`-method co-adaptation run (designs chosen at random, specialists
trained from scratch, so a design's best return says how good it is under the run's
budget). Two measures, Spearman's ρ overall and within graphs:

- in-sample: a generalist trained on the whole store scores every stored design
  (what `propose` reports as its calibration);
- held out: a generalist trained only on the designs of the first half of the run (in the
  order they were built) scores the designs of the second half, with states from the first
  half only, before it has seen any of their experience: a prediction, as when it advises.

Reference without learning: the number of joints (DoF) as the score.

    python -m bench.calibration [--runs out/calibration] [--seed 0] [--cycles 24] [--updates 100,400]
"""

from __future__ import annotations

import argparse
import json
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sgmorph.coadapt import RunSpec, coadapt, make_scale, run_results
from sgmorph.coadapt.plan import pool_graphs
from sgmorph.config import OBJECTIVE_STATES, LearningConfig
from sgmorph.design.advisor import objective_states, pool_objectives
from sgmorph.design.calibration import calibrate, rank_agreement
from sgmorph.design.objective import Objective
from sgmorph.morphology import Morphology
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import find_model, load_generalist, model_folder
from sgmorph.rl.replay import GraphReplay
from sgmorph.rl.training import design_bucket, train_generalist
from sgmorph.store import Store


def in_sample(store: Store, pool: list[Morphology], config: LearningConfig, updates: int, seed: int,
              start_states: int) -> dict[str, Any]:
    """ρ of a generalist trained on everything stored, over every stored design, per states kind."""
    train_generalist(store, "halfcheetah", config, iterations=updates, seed=seed)
    gen, _ = load_generalist(model_folder(store, find_model(store, "generalist", "halfcheetah")), morphology=pool[0])
    row = {}
    for states in OBJECTIVE_STATES:
        objectives = {o.morphology.id: o for o in pool_objectives(gen, store, pool, start_states, seed, states)}
        row[states] = calibrate(store, pool, lambda m, x: objectives[m.id](x)).to_json()
    return row


def held_out(store: Store, root: Path, pool: list[Morphology], config: LearningConfig, updates: int, seed: int,
             start_states: int) -> dict[str, Any]:
    """ρ over the second half of the designs of a generalist trained on the first half only."""
    cycles = run_results(root)["cycles"]
    train, test = cycles[: len(cycles) // 2], cycles[len(cycles) // 2:]
    graphs = {m.id: m for m in pool}
    buckets = []
    for c in train:
        m = graphs[c["morphology"]]
        t = store.load_transitions(m.family, m.id, design_ids=[c["design_id"]])
        buckets.append(design_bucket(m, torch.tensor(c["design"], dtype=torch.float32), t))
    torch.manual_seed(seed)
    gen, replay, rng = Generalist(1, config.graph_sac), GraphReplay(buckets), random.Random(seed)
    for _ in range(updates):
        gen.update(replay.sample(config.graph_sac.batch_per_graph, config.graph_sac.graphs_per_batch, rng=rng))
    gen.actor.eval()
    gen.critic.eval()
    seen = {m: [c["design_id"] for c in train if c["morphology"] == m] for m in graphs}
    row = {}
    for states in OBJECTIVE_STATES:
        rows = []
        for c in test:
            m = graphs[c["morphology"]]
            if not seen[m.id]:
                continue  # no states of this graph yet: the advisor could not score it either
            s_global, s_nodes = objective_states(store, m, start_states, seed, states, design_ids=seen[m.id])
            score = Objective(gen, m, s_global, s_nodes)(np.array([c["design"]]))[0]
            rows.append({"morphology": m.id, "score": float(score), "performance": c["best_return"]})
        row[states] = rank_agreement(rows, min_episodes=1).to_json()
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", default="out/calibration")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cycles", type=int, default=24)
    ap.add_argument("--updates", default="100,400")
    ap.add_argument("--start-states", type=int, default=32)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scale = make_scale("small", cycles=args.cycles)
    spec = RunSpec("halfcheetah", "random", "small", scale, seed=args.seed, precision="float32")
    t0 = time.perf_counter()
    coadapt(args.runs, spec)  # reuses a finished run
    root = Path(args.runs) / spec.run_id
    store = Store(root)
    pool = pool_graphs(spec.family, scale)
    result: dict[str, Any] = {"run": str(root), "collect_s": time.perf_counter() - t0,
                              "dof_reference": calibrate(store, pool, lambda m, x: np.full(len(x), float(m.dof))).to_json(),
                              "in_sample": {}, "held_out": {}}
    config = LearningConfig.from_dict({"graph_sac": {"precision": "float32"}})
    for updates in (int(u) for u in args.updates.split(",")):
        result["in_sample"][updates] = in_sample(store, pool, config, updates, args.seed, args.start_states)
        result["held_out"][updates] = held_out(store, root, pool, config, updates, args.seed, args.start_states)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
