"""Thread settings under load: the work of `train-generalist` (Graph-SAC updates on 640
transitions of 5 HalfCheetah graphs), of `collect --policy sac` (MLP SAC specialist updates,
batch 256, 6 joints) and of `propose`/`score`/`landscape` (objective evaluations of 80 designs x
32 start states on hc6, as one PSO iteration of propose), timed with 1 thread, 2 threads,
2 threads with OMP_WAIT_POLICY=PASSIVE, 2 threads with GOMP_SPINCOUNT=10000 and the commands' default (what `sgmorph` sets up
before torch is imported, then `--threads` not given), on the machine as it is ("idle") and
with a busy-loop process pinned on CPU 0. Each setting has its own process, since
OpenMP reads its wait policy once, when torch loads it; the processes take turns, one timed
block each, the other ones waiting idle, round after round. It prints the median seconds per
call (an update, an evaluation) and the ratio of each setting to the best setting of the same work and load.

    python -m bench.threads_load [--rounds 3] [--seconds 1]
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
    "2 threads, spin 10k": (2, {"GOMP_SPINCOUNT": "10000"}),
    "default": (None, {}),
}
"""Setting name: (torch threads, None for the commands' default; environment added)."""

WORK = ("train-generalist", "collect --policy sac", "objective")
BUSY_LOOP = "import os\nos.sched_setaffinity(0, {0})\nwhile True:\n    pass\n"


def workloads() -> dict[str, Callable[[], object]]:
    """One call of each command's learning work, on fixed random data: a Graph-SAC update, a
    SAC update, an objective evaluation."""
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
    return {
        "train-generalist": lambda: generalist.update(graphs.sample(128, 5, rng=rng)),
        "collect --policy sac": lambda: specialist.update(buffer.sample(256)),
        "objective": lambda: objective.evaluate(designs),
    }


def per_call(call: Callable[[], object], seconds: float) -> float:
    """Seconds per call, over as many calls as fit in `seconds` (at least one), so that a
    setting that collapses under load still ends in bounded time."""
    calls, start = 0, time.perf_counter()
    while calls == 0 or time.perf_counter() - start < seconds:
        call()
        calls += 1
    return (time.perf_counter() - start) / calls


def worker(threads: int | None, seconds: float) -> None:
    """Serve timed blocks: set the threads (None: as the commands set them up: sgmorph_cli
    first, before torch, then set_threads without --threads), warm up, print "ready", then for
    every line read print the seconds per call of each workload as one JSON line."""
    if threads is None:
        from sgmorph_cli import options

        options.set_threads(None)
    else:
        import torch

        torch.set_num_threads(threads)
    work = workloads()
    for call in work.values():
        per_call(call, 0.2)  # warm-up: thread pool, allocator, oneDNN kernels
    print("ready", flush=True)
    for _ in sys.stdin:
        print(json.dumps({name: per_call(call, seconds) for name, call in work.items()}), flush=True)


def start_worker(setting: str, seconds: float) -> subprocess.Popen:
    """A worker process for one setting, its environment without any OpenMP variable but the
    setting's own, warmed up."""
    threads, extra = SETTINGS[setting]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "GOMP_SPINCOUNT")} | extra
    args = [sys.executable, "-m", "bench.threads_load", "--worker", "--seconds", str(seconds)]
    args += [] if threads is None else ["--threads", str(threads)]
    proc = subprocess.Popen(args, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready", f"{setting}: the worker failed"
    return proc


def block(proc: subprocess.Popen) -> dict[str, float]:
    """One timed block of a worker: seconds per call of each workload."""
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("run\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="timed blocks per setting, workload and load")
    parser.add_argument("--seconds", type=float, default=1.0, help="length of a timed block of one workload")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.threads, args.seconds)
        return
    load_before, start = os.getloadavg(), time.perf_counter()
    workers = {setting: start_worker(setting, args.seconds) for setting in SETTINGS}
    results = {load: {w: {s: [] for s in SETTINGS} for w in WORK} for load in ("idle", "busy core")}
    try:
        for r in range(args.rounds):  # settings and loads interleaved: a change of the machine's load hits all alike
            for load, runs in results.items():
                busy = subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) if load == "busy core" else None
                try:
                    order = list(SETTINGS)[r % len(SETTINGS):] + list(SETTINGS)[:r % len(SETTINGS)]
                    for setting in order:
                        measured = block(workers[setting])
                        print(f"round {r + 1}, {load}, {setting}: " + ", ".join(f"{w} {t:.4f} s" for w, t in measured.items()),
                              file=sys.stderr)
                        for work, seconds in measured.items():
                            runs[work][setting].append(seconds)
                finally:
                    if busy is not None:
                        busy.kill()
                        busy.wait()
    finally:
        for proc in workers.values():
            proc.kill()
            proc.wait()
    print(json.dumps(report(results, load_before, os.getloadavg()) | {"wall_s": round(time.perf_counter() - start)}, indent=2))


def report(results: dict[str, dict[str, dict[str, list[float]]]], load_before: tuple[float, ...],
           load_after: tuple[float, ...]) -> dict[str, Any]:
    """Median seconds per call and ratio to the best setting, per load and workload; the
    worst ratio of the default."""
    table: dict[str, Any] = {}
    worst = 0.0
    for load, runs in results.items():
        for work, by_setting in runs.items():
            med = {s: statistics.median(ts) for s, ts in by_setting.items()}
            best = min(med.values())
            table[f"{load} / {work}"] = {s: {"s": round(t, 4), "ratio_to_best": round(t / best, 2)} for s, t in med.items()}
            worst = max(worst, med["default"] / best)
    from sgmorph_cli import options

    return {"cpus": os.cpu_count(), "default_threads": options.DEFAULT_THREADS,
            "load_average_before_after": [round(load_before[0], 2), round(load_after[0], 2)],
            "results": table, "default_worst_ratio_to_best": round(worst, 2)}


if __name__ == "__main__":
    main()
