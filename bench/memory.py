"""What keeping freed memory in the process buys (sgmorph.nn.memory): one Graph-SAC update
(bench.graph_sac_update's 640 transitions of 5 graphs, float32) and one design-objective
evaluation (80 designs x 256 start states on hc6, float32, one pass per design block of
bench.objective's size), each in a child process with sgmorph's setting (keep) and one with
SGMORPH_KEEP_FREED_MEMORY=0 (glibc's own thresholds: system), the two children started in
turn `--runs` times. Each child reports its rate and the minor page faults of its timed part.

    python -m bench.memory [--runs 5] [--updates 15] [--threads 2]
"""

from __future__ import annotations

import json
import os
import random
import resource
import statistics
import subprocess
import sys
import time

from bench.args import arguments

MODES = {"keep": "1", "system": "0"}


def child(updates: int, threads: int) -> dict[str, float]:
    """Updates/s and objective evaluations/s of this process, with the page faults of each."""
    import torch

    from bench.graph_sac_update import replay
    from sgmorph.config import GraphSACConfig
    from sgmorph.design.objective import Objective
    from sgmorph.morphology import load_family
    from sgmorph.rl.graph_sac import Generalist

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    data, rng = replay(), random.Random(0)
    generalist = Generalist(1, GraphSACConfig(precision="float32"))
    batches = [data.sample(128, 5, rng=rng) for _ in range(updates + 3)]
    m = load_family("halfcheetah").morphology("hc6")
    hc6 = Generalist(m.design_space.params_per_node, GraphSACConfig(precision="float32"))
    g = torch.Generator().manual_seed(0)
    objective = Objective(hc6, m, torch.randn(256, 5, generator=g), torch.randn(256, m.dof, 2, generator=g), 16384)
    designs = torch.as_tensor(m.design_space.sample(80, seed=0))

    def timed(fn, repeats: int) -> tuple[float, int]:
        faults, start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
        for i in range(repeats):
            fn(i)
        return repeats / (time.perf_counter() - start), resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults

    for b in batches[:3]:
        generalist.update(b)
    objective.evaluate(designs)
    update_rate, update_faults = timed(lambda i: generalist.update(batches[3 + i]), updates)
    objective_rate, objective_faults = timed(lambda i: objective.evaluate(designs), 3)
    return {"updates_per_s": update_rate, "update_faults": update_faults / updates,
            "objective_per_s": objective_rate, "objective_faults": objective_faults / 3}


def main() -> None:
    args = arguments(__doc__, runs=5, updates=15, threads=2, child="")
    if args.child:
        print(json.dumps(child(args.updates, args.threads)))
        return
    results: dict[str, list[dict[str, float]]] = {mode: [] for mode in MODES}
    for _ in range(args.runs):
        for mode, value in MODES.items():
            env = {**os.environ, "SGMORPH_KEEP_FREED_MEMORY": value}
            out = subprocess.run([sys.executable, "-m", "bench.memory", "--child", mode, "--updates", str(args.updates),
                                  "--threads", str(args.threads)], env=env, check=True, capture_output=True, text=True)
            results[mode].append(json.loads(out.stdout.splitlines()[-1]))
    median = {mode: {key: round(statistics.median(r[key] for r in runs), 2) for key in runs[0]}
              for mode, runs in results.items()}
    print(json.dumps({
        "threads": args.threads, "load_average": os.getloadavg()[0], "median": median,
        "ratio_keep_to_system": {key: round(median["keep"][key] / median["system"][key], 2)
                                 for key in ("updates_per_s", "objective_per_s")},
    }, indent=2))


if __name__ == "__main__":
    main()
