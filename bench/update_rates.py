"""Shared timing of learning updates: variants against a plain reference, alternately in one process."""

from __future__ import annotations

import json
import os
import statistics
import time
from typing import Callable

import torch

from sgmorph.nn.precision import resolve_precision


def plain_polyak(sources: list, targets: list, tau: float) -> None:
    """The references' target update: a Python loop over parameter pairs (as CleanRL writes it)."""
    with torch.no_grad():
        for p, tp in zip(sources, targets):
            tp.data.copy_(tau * p.data + (1 - tau) * tp.data)


def rate(update: Callable[[], object], n: int) -> tuple[float, float]:
    """(updates per wall-clock second, updates per CPU second of this process)."""
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        update()
    return n / (time.perf_counter() - start), n / (time.process_time() - cpu)


def compare(variants: dict[str, Callable[[], object]], runs: int, updates: int, threads: int, warmup: int) -> None:
    """Time every variant `runs` times (in turn, after a warm-up) and print medians and ratios
    to the variant named "plain" as JSON."""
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
    print(json.dumps(report))
