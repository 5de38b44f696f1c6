"""Shared timing of learning updates: variants against a plain reference, alternately in one process."""

from __future__ import annotations

import json
import os
import statistics
import time
from typing import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

from sgmorph.nn.precision import resolve_precision


def plain_polyak(sources: list, targets: list, tau: float) -> None:
    """The references' target update: a Python loop over parameter pairs (as CleanRL writes it)."""
    with torch.no_grad():
        for p, tp in zip(sources, targets):
            tp.data.copy_(tau * p.data + (1 - tau) * tp.data)


def peak_matmul_gflops(size: int = 2048, repeats: int = 10) -> float:
    """This host's float32 matrix-product rate (GFLOP/s) at the current thread count: the fastest
    of `repeats` size x size x size products. Large products run closest to the CPU's peak, so
    GFLOP per update divided by this bounds the update rate of any float32 implementation."""
    generator = torch.Generator().manual_seed(0)
    a, b = torch.randn(size, size, generator=generator), torch.randn(size, size, generator=generator)
    a @ b  # warm-up: thread pool, allocator
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9


def gflop_per_call(fn: Callable[[], object]) -> float:
    """Matrix-product GFLOP of one call of fn, forward and backward (torch's FlopCounterMode;
    element-wise work is not counted, so the bound it gives is generous)."""
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops() / 1e9


def float32_ceiling(variants: dict[str, Callable[[], object]], names: list[str]) -> dict[str, object]:
    """GFLOP per update of the named variants, the host's float32 product rate, and so the most
    updates/s these variants could reach here in float32 if every product ran at that rate."""
    peak = peak_matmul_gflops()
    gflop = {name: gflop_per_call(variants[name]) for name in names}
    return {"peak_gflops": round(peak, 1), "gflop_per_update": {k: round(v, 3) for k, v in gflop.items()},
            "max_updates_per_s": {k: round(peak / v, 1) for k, v in gflop.items()}}


def rate(update: Callable[[], object], n: int) -> tuple[float, float]:
    """(updates per wall-clock second, updates per CPU second of this process)."""
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        update()
    return n / (time.perf_counter() - start), n / (time.process_time() - cpu)


def compare(variants: dict[str, Callable[[], object]], runs: int, updates: int, threads: int, warmup: int,
            float32: list[str]) -> None:
    """Time every variant `runs` times (in turn, after a warm-up) and print medians, ratios to
    the variant named "plain" and the float32 ceiling of "plain" and the `float32` variants as JSON."""
    for fn in variants.values():
        rate(fn, warmup)
    wall: dict[str, list[float]] = {name: [] for name in variants}
    cpu: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(runs):
        for name, fn in variants.items():
            w, c = rate(fn, updates)
            wall[name].append(w)
            cpu[name].append(c)
    report: dict[str, object] = {
        "threads": threads,
        "load_average": round(os.getloadavg()[0], 2),
        "auto_precision": resolve_precision("auto"),  # what the default picks on this CPU
    }
    for label, res in (("wall", wall), ("per_cpu_second", cpu)):
        med = {k: statistics.median(v) for k, v in res.items()}
        report[label] = {
            "runs": {k: [round(x, 2) for x in v] for k, v in res.items()},
            "median": {k: round(v, 2) for k, v in med.items()},
            "ratio_to_plain": {k: round(v / med["plain"], 2) for k, v in med.items() if k != "plain"},
        }
    report["float32_ceiling"] = float32_ceiling(variants, ["plain", *float32])
    print(json.dumps(report))
