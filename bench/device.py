"""The learning core on a chosen device (--device, default auto) against the CPU, in one run:
the MLP SAC update (batch 256), the Graph-SAC update (640 transitions: 128 from each of hc2,
hc3b, hc4, hc5f, hc6), one objective evaluation (80 designs x 256 states on hc6) and one
paper-scale co-adaptation episode of hc6 (600 simulator steps with the specialist acting on
the device, 1,000 MLP and 100 Graph-SAC updates, through the coadapt loop's own code:
run_episode, SpecialistPolicy.observe, GeneralistLearner.refresh/train).

Both devices run the same code; only `device` differs. Each figure is the median of --runs.
Times on a GPU are taken after torch.cuda.synchronize(). Where the episode's updates are
fewer than the paper's (--mlp-iters/--gnn-iters, e.g. to fit 5 minutes on a slow CPU), the
episode time is extrapolated from the measured per-update times and says so. With
--device cpu (or auto without a GPU) only the CPU is timed.

    python -m bench.device [--device auto] [--runs 3] [--threads 0] [--cpu-mlp-iters 200] [--cpu-gnn-iters 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from typing import Any, Callable

import torch

from sgmorph.coadapt.learner import GeneralistLearner
from sgmorph.coadapt.loop import learning_config
from sgmorph.coadapt.scales import SCALES
from sgmorph.collect import RandomPolicy, collect, run_episode
from sgmorph.design.objective import Objective
from sgmorph.morphology import get_morphology
from sgmorph.nn.device import CPU, describe_device, generator_on, resolve_device, to_device
from sgmorph.nn.precision import resolve_precision
from sgmorph.rl.replay import ReplayBuffer
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.sim import MorphEnv
from sgmorph.store import Store

MORPHOLOGIES = ("hc2", "hc3b", "hc4", "hc5f", "hc6")
PAPER_MLP_ITERS, PAPER_GNN_ITERS, PAPER_EPISODES = 1000, 100, 5700
"""Updates per episode and episodes of a paper-scale run (docs/coadapt.md)."""


def note(text: str) -> None:
    """Progress on stderr (stdout is the JSON)."""
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else platform.machine())."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def per_call(fn: Callable[[], Any], calls: int, device: torch.device, runs: int) -> float:
    """Median seconds per call of `fn` over `runs` runs of `calls` calls (after one warm-up run)."""
    times = []
    for r in range(runs + 1):
        sync(device)
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        sync(device)
        if r > 0:
            times.append((time.perf_counter() - t0) / calls)
    return statistics.median(times)


def time_device(device: torch.device, store: Store, runs: int, mlp_iters: int, gnn_iters: int) -> dict[str, Any]:
    """Every figure of this benchmark on one device."""
    torch.manual_seed(0)
    config = learning_config(SCALES["paper"])
    hc6 = get_morphology("halfcheetah", "hc6")
    design = hc6.design_space.sample(seed=4)

    spec = Specialist(5 + 2 * hc6.dof, hc6.dof, config.sac, device)
    buffer = ReplayBuffer(spec.obs_dim, spec.action_dim, 100_000, device)
    g = torch.Generator().manual_seed(0)
    buffer.add(*(torch.randn(10_000, d, generator=g) for d in (spec.obs_dim, spec.action_dim)),
               torch.randn(10_000, generator=g), torch.randn(10_000, spec.obs_dim, generator=g), torch.zeros(10_000))
    generator = generator_on(device, 0)
    mlp_s = per_call(lambda: spec.update(buffer.sample(256, generator)), 50, device, runs)
    note(f"{device}: MLP SAC update {1e3 * mlp_s:.2f} ms")

    learner = GeneralistLearner(store, "halfcheetah", config, "bench", 0, device)
    learner.restore()
    key = learner.refresh(hc6, design)
    graph_s = per_call(lambda: learner.train(10, key, 1), 1, device, runs) / 10  # 128 x 5 graphs per batch
    note(f"{device}: Graph-SAC update {1e3 * graph_s:.1f} ms")

    s0 = store.load_transitions("halfcheetah", "hc6")
    objective = Objective(learner.ensure_generalist(1), hc6, to_device(s0.obs_global[:256], device),
                          to_device(s0.obs_nodes[:256], device), precision=config.graph_sac.precision)
    designs = hc6.design_space.sample(80, seed=1)
    objective_s = per_call(lambda: objective.evaluate(designs), 1, device, runs)
    note(f"{device}: objective 80 x 256 {1e3 * objective_s:.0f} ms")

    policy = SpecialistPolicy(Specialist(5 + 2 * hc6.dof, hc6.dof, config.sac, device), mlp_iters, seed=0)
    env = MorphEnv(hc6, design, max_steps=600)
    episodes = []
    for r in range(runs):
        t0 = time.perf_counter()
        episode = run_episode(env, policy, seed=100 + r)
        t1 = time.perf_counter()
        policy.observe(episode)  # mlp_iters updates, losses read once
        t2 = time.perf_counter()
        learner.train(gnn_iters, key, 1)
        sync(device)
        t3 = time.perf_counter()
        episodes.append({"steps": len(episode), "steps_s": t1 - t0, "mlp_s": t2 - t1, "gnn_s": t3 - t2})
        note(f"{device}: episode {r + 1}: {episodes[-1]}")
    env.close()
    med = {k: statistics.median(e[k] for e in episodes) for k in ("steps_s", "mlp_s", "gnn_s")}
    paper_s = med["steps_s"] + med["mlp_s"] * PAPER_MLP_ITERS / mlp_iters + med["gnn_s"] * PAPER_GNN_ITERS / gnn_iters
    return {
        "device": describe_device(device),
        "precision_auto": resolve_precision("auto", device),
        "mlp_sac_update_ms": round(1e3 * mlp_s, 3),
        "graph_sac_update_ms": round(1e3 * graph_s, 3),
        "objective_80x256_ms": round(1e3 * objective_s, 2),
        "episode": {
            "measured": {"mlp_iters": mlp_iters, "gnn_iters": gnn_iters, **{k: round(v, 3) for k, v in med.items()}},
            "paper_episode_s": round(paper_s, 2),
            "extrapolated": mlp_iters != PAPER_MLP_ITERS or gnn_iters != PAPER_GNN_ITERS,
            "paper_run_h": round(paper_s * PAPER_EPISODES / 3600, 1),
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N (timed beside the CPU)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--cpu-mlp-iters", type=int, default=200, help="MLP updates of the CPU's episode (extrapolated to 1,000)")
    parser.add_argument("--cpu-gnn-iters", type=int, default=20, help="Graph-SAC updates of the CPU's episode (extrapolated to 100)")
    args = parser.parse_args()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    if args.threads:
        torch.set_num_threads(args.threads)
    chosen = resolve_device(args.device)
    with tempfile.TemporaryDirectory() as root:
        store = Store(root)
        for k, mid in enumerate(MORPHOLOGIES):  # one 600-step episode per graph fills the generalist's replay
            m = get_morphology("halfcheetah", mid)
            collect(store, m, m.design_space.sample(seed=k), 1, RandomPolicy(m.dof, k), seed=k, max_steps=600)
        note("replay filled: one 600-step episode of each graph")
        results = {}
        if chosen != CPU:
            results["chosen"] = time_device(chosen, store, args.runs, PAPER_MLP_ITERS, PAPER_GNN_ITERS)
        results["cpu"] = time_device(CPU, store, args.runs, args.cpu_mlp_iters, args.cpu_gnn_iters)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    out: dict[str, Any] = {"host": cpu_model(), "cpus": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 1),
                           "wall_s": round(wall, 1), "process_cpu_s": round(cpu, 1),  # cpu/wall < threads: a busy host
                           "threads": torch.get_num_threads(), "torch": torch.__version__,
                           "cuda_devices": torch.cuda.device_count() if torch.cuda.is_available() else 0, **results}
    if "chosen" in results:
        c, p = results["chosen"], results["cpu"]
        out["speedup_over_cpu"] = {
            "mlp_sac_update": round(p["mlp_sac_update_ms"] / c["mlp_sac_update_ms"], 2),
            "graph_sac_update": round(p["graph_sac_update_ms"] / c["graph_sac_update_ms"], 2),
            "objective": round(p["objective_80x256_ms"] / c["objective_80x256_ms"], 2),
            "paper_episode": round(p["episode"]["paper_episode_s"] / c["episode"]["paper_episode_s"], 2),
        }
    else:
        out["note"] = "no CUDA device: torch sees none; the CPU only was timed"
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
