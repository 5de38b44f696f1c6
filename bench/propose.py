"""Benchmark: `sgmorph propose` over the 7 halfcheetah graphs with the default PSO
(80 particles, 50 iterations, 32 start states per graph, 1 torch thread), end to end as a user runs it.

The store is built first (not timed): 2 random designs x `--episodes` short random-policy
episodes per graph and a freshly initialised generalist registered in it. The timed part is
one `sgmorph propose --env halfcheetah --top 7 --json` process (start-up, loading, 7 PSO
runs, recording the proposal).

    python -m bench.propose [--store /tmp/sgmorph-bench-propose] [--precision float32]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

from sgmorph.collect import RandomPolicy, collect
from sgmorph.config import LearningConfig
from sgmorph.morphology import load_family
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import save_model
from sgmorph.store import Store


def build_store(root: Path, episodes: int) -> None:
    """Episodes of every halfcheetah graph and one registered (untrained) generalist."""
    store = Store(root)
    for k, m in enumerate(load_family("halfcheetah").morphologies):
        for j in range(2):
            collect(store, m, "random", episodes, RandomPolicy(m.dof, seed=k), seed=1000 * k + j, max_steps=5)
    torch.manual_seed(0)
    save_model(store, "generalist", Generalist(1), {"family": "halfcheetah"}, LearningConfig())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--store", type=Path, default=Path("/tmp/sgmorph-bench-propose"))
    ap.add_argument("--episodes", type=int, default=40, help="episodes per design when building the store")
    ap.add_argument("--precision", default=None, help="pass --precision to propose (default: propose's own)")
    args = ap.parse_args()
    if not (args.store / "models").is_dir():
        build_store(args.store, args.episodes)
    cmd = [str(Path(sys.executable).parent / "sgmorph"), "propose", "--env", "halfcheetah", "--top", "7", "--json",
           "--store", str(args.store)]
    if args.precision:
        cmd += ["--precision", args.precision]
    t = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    wall = time.perf_counter() - t
    rows = json.loads(out)
    print(json.dumps({
        "command": " ".join(cmd[1:]),
        "wall_s": wall,
        "graphs": len(rows),
        "best": {k: rows[0][k] for k in ("morphology", "score", "uncertainty")},
        "load_average": os.getloadavg(),
    }, indent=2))


if __name__ == "__main__":
    main()
