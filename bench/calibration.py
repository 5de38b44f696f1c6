"""Advisory quality, in-sample: how well o(ξ, G) orders stored designs by their achieved
performance, for each choice of what the objective averages over (--states) and for
generalists trained offline for several numbers of updates.

The store is a `random`-method co-adaptation run (designs chosen at random, specialists
trained from scratch, so a design's best return says how good it is under the run's
budget). For each update count a fresh generalist is trained on the whole store
(`train_generalist`), then `calibrate` gives Spearman's ρ overall and within graphs.
A reference that knows no learning: the number of joints (DoF) as the score.

    python -m bench.calibration [--runs out/calibration] [--seed 0] [--cycles 24] [--updates 100,400]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from sgmorph.coadapt import RunSpec, coadapt, make_scale
from sgmorph.coadapt.plan import pool_graphs
from sgmorph.config import OBJECTIVE_STATES, LearningConfig
from sgmorph.design.advisor import pool_objectives
from sgmorph.design.calibration import calibrate
from sgmorph.rl.models import find_model, load_generalist, model_folder
from sgmorph.rl.training import train_generalist
from sgmorph.store import Store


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
    coadapt(args.runs, spec)
    root = Path(args.runs) / spec.run_id
    store = Store(root)
    pool = pool_graphs("halfcheetah", scale)
    result = {"run": str(root), "collect_s": time.perf_counter() - t0, "by_updates": {}}
    dof = calibrate(store, pool, lambda m, x: np.full(len(x), float(m.dof)))
    result["dof_reference"] = dof.to_json()
    config = LearningConfig.from_dict({"graph_sac": {"precision": "float32"}})
    for updates in (int(u) for u in args.updates.split(",")):
        t = time.perf_counter()
        train_generalist(store, "halfcheetah", config, iterations=updates, seed=args.seed)
        gen, _ = load_generalist(model_folder(store, find_model(store, "generalist", "halfcheetah")), morphology=pool[0])
        row = {"train_s": time.perf_counter() - t}
        for states in OBJECTIVE_STATES:
            objectives = {o.morphology.id: o for o in pool_objectives(gen, store, pool, args.start_states, args.seed, states)}
            row[states] = calibrate(store, pool, lambda m, x: objectives[m.id](x)).to_json()
        result["by_updates"][updates] = row
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
