"""Thread settings under load: the work of `train-generalist` (Graph-SAC updates on 640
transitions of 5 HalfCheetah graphs), of `collect --policy sac` (MLP SAC specialist updates,
batch 256, 6 joints) and of `propose`/`score`/`landscape` (objective evaluations of 80 designs x
32 start states on hc6, as one PSO iteration of propose), timed with 1 thread, 2 threads,
2 threads with OMP_WAIT_POLICY=PASSIVE, and the commands' default (what `sgmorph` sets up
before torch is imported, then `--threads` not given), on the machine as it is ("idle") and
with a busy-loop process pinned on CPU 0. Each setting runs in a fresh process, since
OpenMP reads its wait policy once, when torch loads it. It prints the median seconds per
block of work and the ratio of each setting to the best setting of the same work and load.

    python -m bench.threads_load [--repeats 3] [--rounds 1]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import time
from typing import Any, Callable

SETTINGS: dict[str, tuple[int | None, dict[str, str]]] = {
    "1 thread": (1, {}),
    "2 threads": (2, {}),
    "2 threads, passive": (2, {"OMP_WAIT_POLICY": "PASSIVE"}),
    "default": (None, {}),
}
"""Setting name: (torch threads, None for the commands' default; environment added)."""

WORK = ("train-generalist", "collect --policy sac", "objective")
BUSY_LOOP = "import os\nos.sched_setaffinity(0, {0})\nwhile True:\n    pass\n"


def workloads() -> dict[str, Callable[[], object]]:
    """One block of each command's learning work (~0.5-2 s on one core), on fixed random data."""
    import torch

    from bench.graph_sac_update import replay
    from sgmorph.config import GraphSACConfig, SACConfig
    from sgmorph.design.objective import Objective
    from sgmorph.morphology import load_family
    from sgmorph.rl.graph_sac import Generalist
    from sgmorph.rl.replay import ReplayBuffer
    from sgmorph.rl.sac import Specialist

    torch.manual_seed(0)
    graphs, rng = replay(), random.Random(0)
    generalist = Generalist(1, GraphSACConfig())
    obs_dim, act_dim, m = 17, 6, 20_000
    buffer = ReplayBuffer(obs_dim, act_dim, m)
    buffer.add(torch.randn(m, obs_dim), torch.rand(m, act_dim) * 2 - 1, torch.randn(m), torch.randn(m, obs_dim), torch.zeros(m))
    specialist = Specialist(obs_dim, act_dim, SACConfig())
    hc6 = load_family("halfcheetah").morphology("hc6")
    g = torch.Generator().manual_seed(0)
    objective = Objective(generalist, hc6, torch.randn(32, 5, generator=g), torch.randn(32, 6, 2, generator=g), precision="auto")
    designs = torch.as_tensor(hc6.design_space.sample(80, seed=0))

    def updates(n: int, update: Callable[[], object]) -> Callable[[], None]:
        def block() -> None:
            for _ in range(n):
                update()

        return block

    return {
        "train-generalist": updates(10, lambda: generalist.update(graphs.sample(128, 5, rng=rng))),
        "collect --policy sac": updates(100, lambda: specialist.update(buffer.sample(256))),
        "objective": updates(5, lambda: objective.evaluate(designs)),
    }


def worker(threads: int | None, repeats: int) -> dict[str, float]:
    """Median seconds per block of each workload in this process, under `threads` (None: as the
    commands set it up: sgmorph_cli first, before torch, then set_threads without --threads)."""
    if threads is None:
        from sgmorph_cli import common

        common.set_threads(None)
    else:
        import torch

        torch.set_num_threads(threads)
    work = workloads()
    for block in work.values():
        block()  # warm-up: thread pool, allocator, oneDNN kernels
    times: dict[str, list[float]] = {name: [] for name in work}
    for _ in range(repeats):
        for name, block in work.items():
            t = time.perf_counter()
            block()
            times[name].append(time.perf_counter() - t)
    return {name: statistics.median(ts) for name, ts in times.items()}


def measure(setting: str, repeats: int) -> dict[str, float]:
    """Run one setting's worker in a fresh process; its medians."""
    threads, extra = SETTINGS[setting]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")} | extra
    args = [sys.executable, "-m", "bench.threads_load", "--worker", "--repeats", str(repeats)]
    args += [] if threads is None else ["--threads", str(threads)]
    out = subprocess.run(args, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks per workload and process")
    parser.add_argument("--rounds", type=int, default=1, help="times every setting runs under each load")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.threads, args.repeats)))
        return
    results: dict[str, dict[str, dict[str, list[float]]]] = {}
    load_before = os.getloadavg()
    for load in ("idle", "busy core"):
        busy = subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) if load == "busy core" else None
        try:
            runs: dict[str, dict[str, list[float]]] = {w: {s: [] for s in SETTINGS} for w in WORK}
            for _ in range(args.rounds):
                for setting in SETTINGS:
                    for work, seconds in measure(setting, args.repeats).items():
                        runs[work][setting].append(seconds)
            results[load] = runs
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()
    print(json.dumps(report(results, load_before, os.getloadavg()), indent=2))


def report(results: dict[str, dict[str, dict[str, list[float]]]], load_before: tuple[float, ...],
           load_after: tuple[float, ...]) -> dict[str, Any]:
    """Median seconds per block and ratio to the best setting, per load and workload; the
    worst ratio of the default."""
    table: dict[str, Any] = {}
    worst = 0.0
    for load, runs in results.items():
        for work, by_setting in runs.items():
            med = {s: statistics.median(ts) for s, ts in by_setting.items()}
            best = min(med.values())
            table[f"{load} / {work}"] = {s: {"s": round(t, 3), "ratio_to_best": round(t / best, 2)} for s, t in med.items()}
            worst = max(worst, med["default"] / best)
    from sgmorph_cli import common

    return {"cpus": os.cpu_count(), "default_threads": common.DEFAULT_THREADS,
            "load_average_before_after": [round(load_before[0], 2), round(load_after[0], 2)],
            "results": table, "default_worst_ratio_to_best": round(worst, 2)}


if __name__ == "__main__":
    main()
