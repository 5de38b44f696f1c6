"""The learning core on a chosen device (--device, default auto) against the CPU, in one run:
the MLP SAC update (batch 256), the Graph-SAC update (640 transitions: 128 from each of 5
(G, ξ) buckets drawn as a run draws them), one objective evaluation (80 designs x 256 states
on hc6) and one paper-scale co-adaptation episode of hc6 (600 simulator steps with the
specialist acting on the device, 1,000 MLP and 100 Graph-SAC updates, through the coadapt
loop's own code: run_episode, SpecialistPolicy.observe, GeneralistLearner.refresh/train).

The generalist's replay is paper-scale: --buckets (G, ξ) buckets (default 114, a paper-scale
run's: 2 designs of each of the 7 halfcheetah graphs, then designs of random graphs), each
one short random episode. Before the Graph-SAC updates are timed, --warmup batches are drawn
as the updates draw them (host work only) so that the cached batch layouts are those of a
long run; the share of timed batches that found their layout cached is printed
("layout_cache_hit_rate").

On a GPU it also times the two updates in every precision (float32, tf32, bfloat16: "auto"
is tf32 there until bfloat16 measures faster) and the objective with the CPU's chunk; with
--capture, the MLP update compiled with torch.compile(mode="reduce-overhead") (CUDA graphs),
an experiment that sgmorph's own updates do not use.

Both devices run the same code; only `device` differs. Each figure is the median of --runs.
Times on a GPU are taken after torch.cuda.synchronize(). Where the episode's updates are
fewer than the paper's (--mlp-iters/--gnn-iters, e.g. to fit 5 minutes on a slow CPU), the
episode time is extrapolated from the measured per-update times and says so. With
--device cpu (or auto without a GPU) only the CPU is timed.

    python -m bench.device [--device auto] [--runs 3] [--threads 0] [--cpu-mlp-iters 200] [--cpu-gnn-iters 20]
                           [--buckets 114] [--fill-steps 200] [--warmup 2000] [--capture]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import random
import statistics
import sys
import tempfile
import time
from typing import Any, Callable

import numpy as np
import torch

from sgmorph.coadapt.learner import GeneralistLearner
from sgmorph.coadapt.loop import learning_config
from sgmorph.coadapt.scales import SCALES
from sgmorph.collect import RandomPolicy, collect, run_episode
from sgmorph.design.objective import DEFAULT_CHUNK, Objective
from sgmorph.morphology import get_morphology, load_family
from sgmorph.nn.device import CPU, describe_device, generator_on, resolve_device, to_device
from sgmorph.nn.graph_batch import graph_structure
from sgmorph.nn.precision import TF32, resolve_precision
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import GraphReplay, ReplayBuffer
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.sim import MorphEnv
from sgmorph.store import Store

PAPER_MLP_ITERS, PAPER_GNN_ITERS, PAPER_EPISODES = 1000, 100, 5700
"""Updates per episode and episodes of a paper-scale run (docs/coadapt.md)."""
PAPER_BUCKETS = 114
"""(G, ξ) buckets of a paper-scale run's generalist: 2 designs of each of 7 graphs, then 100 designs."""
GPU_PRECISIONS = ("float32", TF32, "bfloat16")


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


def fill_store(store: Store, buckets: int, steps: int) -> np.ndarray:
    """`buckets` (G, ξ) of halfcheetah, one random episode of up to `steps` steps each: 2
    designs of each graph first, then designs of random graphs. Returns the first hc6 design."""
    graphs = list(load_family("halfcheetah").morphologies)
    rng = random.Random(0)
    designs = []
    for k in range(max(buckets, 2 * len(graphs))):
        m = graphs[k % len(graphs)] if k < 2 * len(graphs) else rng.choice(graphs)
        designs.append((m.id, m.design_space.sample(seed=k)))
        collect(store, m, designs[-1][1], 1, RandomPolicy(m.dof, k), seed=k, max_steps=steps)
    return next(d for mid, d in designs if mid == "hc6")


def hit_rate(before: Any) -> float:
    """The share of graph_structure calls since `before` (its cache_info) that hit its cache."""
    now = graph_structure.cache_info()
    hits, misses = now.hits - before.hits, now.misses - before.misses
    return round(hits / max(1, hits + misses), 4)


def update_per_precision(device: torch.device, config: Any, replay: GraphReplay, current: int,
                         runs: int) -> dict[str, dict[str, float]]:
    """MLP SAC and Graph-SAC update times (ms) on `device` in every precision of GPU_PRECISIONS."""
    hc6 = get_morphology("halfcheetah", "hc6")
    out = {}
    for precision in GPU_PRECISIONS:
        torch.manual_seed(0)
        spec = Specialist(5 + 2 * hc6.dof, hc6.dof, dataclasses.replace(config.sac, precision=precision), device)
        buffer = filled_buffer(spec, device)
        generator = generator_on(device, 0)
        mlp_s = per_call(lambda: spec.update(buffer.sample(256, generator)), 50, device, runs)
        c = dataclasses.replace(config.graph_sac, precision=precision)
        gen, rng = Generalist(hc6.design_space.params_per_node, c, device), random.Random(0)
        graph_s = per_call(lambda: gen.update(replay.sample(c.batch_per_graph, c.graphs_per_batch, current, rng,
                                                            generator)), 10, device, runs)
        out[precision] = {"mlp_sac_update_ms": round(1e3 * mlp_s, 3), "graph_sac_update_ms": round(1e3 * graph_s, 3)}
        note(f"{device}: {precision}: {out[precision]}")
    return out


def filled_buffer(spec: Specialist, device: torch.device) -> ReplayBuffer:
    """A replay buffer on `device` with 10,000 random transitions of `spec`'s sizes."""
    buffer = ReplayBuffer(spec.obs_dim, spec.action_dim, 100_000, device)
    g = torch.Generator().manual_seed(0)
    buffer.add(*(torch.randn(10_000, d, generator=g) for d in (spec.obs_dim, spec.action_dim)),
               torch.randn(10_000, generator=g), torch.randn(10_000, spec.obs_dim, generator=g), torch.zeros(10_000))
    return buffer


def captured_update(spec: Specialist, buffer: ReplayBuffer, device: torch.device, runs: int,
                    eager_s: float) -> dict[str, Any]:
    """The MLP SAC update (its batch drawn inside) under torch.compile(mode="reduce-overhead"):
    its time and its ratio to the eager update, or the error that stopped it."""
    generator = generator_on(device, 0)
    step = torch.compile(lambda: spec.update(buffer.sample(256, generator)), mode="reduce-overhead")
    try:
        for _ in range(5):  # compiles and records the graphs
            step()
        captured_s = per_call(step, 50, device, runs)
    except Exception as exc:  # an experiment: its failure is a result to print, not the end of the run
        return {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"}
    return {"mlp_sac_update_ms": round(1e3 * captured_s, 3), "speedup_over_eager": round(eager_s / captured_s, 2)}


def time_device(device: torch.device, store: Store, design: np.ndarray, runs: int, mlp_iters: int, gnn_iters: int,
                warmup: int, capture: bool) -> dict[str, Any]:
    """Every figure of this benchmark on one device (`design`: a stored design of hc6)."""
    torch.manual_seed(0)
    config = learning_config(SCALES["paper"])
    hc6 = get_morphology("halfcheetah", "hc6")

    spec = Specialist(5 + 2 * hc6.dof, hc6.dof, config.sac, device)
    buffer = filled_buffer(spec, device)
    generator = generator_on(device, 0)
    mlp_s = per_call(lambda: spec.update(buffer.sample(256, generator)), 50, device, runs)
    note(f"{device}: MLP SAC update {1e3 * mlp_s:.2f} ms")

    learner = GeneralistLearner(store, "halfcheetah", config, "bench", 0, device)
    learner.restore()
    key = learner.refresh(hc6, design)
    replay = GraphReplay(list(learner.buckets.values()))
    current = list(learner.buckets).index(key)
    c, rng = config.graph_sac, random.Random(1)
    graph_structure.cache_clear()
    start = graph_structure.cache_info()
    for _ in range(warmup):  # the layouts a long run has met, built and cached as the updates build them
        replay.sample(c.batch_per_graph, c.graphs_per_batch, current, rng, generator)
    warm = hit_rate(start)
    before = graph_structure.cache_info()
    graph_s = per_call(lambda: learner.train(10, key, 1), 1, device, runs) / 10  # 128 x 5 buckets per batch
    timed_hits = hit_rate(before)
    note(f"{device}: Graph-SAC update {1e3 * graph_s:.1f} ms ({len(replay.buckets)} buckets, "
         f"layout cache hits {timed_hits:.1%} timed, {warm:.1%} in warm-up)")

    s0 = store.load_transitions("halfcheetah", "hc6")
    objective = Objective(learner.ensure_generalist(1), hc6, to_device(s0.obs_global[:256], device),
                          to_device(s0.obs_nodes[:256], device), precision=config.graph_sac.precision)
    designs = hc6.design_space.sample(80, seed=1)
    objective_s = per_call(lambda: objective.evaluate(designs), 1, device, runs)
    note(f"{device}: objective 80 x 256 {1e3 * objective_s:.0f} ms (chunk {objective.chunk_transitions})")
    extra: dict[str, Any] = {}
    if device.type == "cuda":
        cpu_chunk = Objective(objective.generalist, hc6, objective.start_global, objective.start_nodes,
                              DEFAULT_CHUNK, config.graph_sac.precision)
        extra["objective_80x256_cpu_chunk_ms"] = round(1e3 * per_call(lambda: cpu_chunk.evaluate(designs), 1,
                                                                      device, runs), 2)
        extra["precisions"] = update_per_precision(device, config, replay, current, runs)
        p = extra["precisions"]
        extra["bfloat16_speedup_over_tf32"] = {
            k: round(p[TF32][k] / p["bfloat16"][k], 2) for k in ("mlp_sac_update_ms", "graph_sac_update_ms")}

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
    if capture and device.type == "cuda":  # last: a compilation that fails or hangs costs no other figure
        extra["captured"] = captured_update(spec, buffer, device, runs, mlp_s)
        note(f"{device}: captured MLP SAC update: {extra['captured']}")
    med = {k: statistics.median(e[k] for e in episodes) for k in ("steps_s", "mlp_s", "gnn_s")}
    paper_s = med["steps_s"] + med["mlp_s"] * PAPER_MLP_ITERS / mlp_iters + med["gnn_s"] * PAPER_GNN_ITERS / gnn_iters
    return {
        "device": describe_device(device),
        "precision_auto": resolve_precision("auto", device),
        "mlp_sac_update_ms": round(1e3 * mlp_s, 3),
        "graph_sac_update_ms": round(1e3 * graph_s, 3),
        "generalist_buckets": len(replay.buckets),
        "layout_cache_hit_rate": timed_hits,
        "layout_cache_hit_rate_warmup": warm,
        "objective_80x256_ms": round(1e3 * objective_s, 2),
        "objective_chunk": objective.chunk_transitions,
        **extra,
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
    parser.add_argument("--buckets", type=int, default=PAPER_BUCKETS, help="(G, ξ) buckets of the generalist's replay")
    parser.add_argument("--fill-steps", type=int, default=200, help="steps of each bucket's one random episode")
    parser.add_argument("--warmup", type=int, default=2000, help="batches drawn before the Graph-SAC updates are timed")
    parser.add_argument("--capture", action="store_true", help="also time the MLP update captured (GPU only)")
    args = parser.parse_args()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    if args.threads:
        torch.set_num_threads(args.threads)
    chosen = resolve_device(args.device)
    with tempfile.TemporaryDirectory() as root:
        store = Store(root)
        design = fill_store(store, args.buckets, args.fill_steps)
        note(f"replay filled: {args.buckets} designs of the 7 graphs (at least 14), one episode of up to {args.fill_steps} steps each")
        results = {}
        if chosen != CPU:
            results["chosen"] = time_device(chosen, store, design, args.runs, PAPER_MLP_ITERS, PAPER_GNN_ITERS, args.warmup,
                                            args.capture)
        results["cpu"] = time_device(CPU, store, design, args.runs, args.cpu_mlp_iters, args.cpu_gnn_iters, args.warmup,
                                     False)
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
