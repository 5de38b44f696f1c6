"""Shared timing of single operations (bench.tanh, bench.aggregate): every part (forward,
forward and backward) of every variant, in turn in one process, as median calls per second."""

from __future__ import annotations

import json
import os
import statistics
import time
from typing import Callable

Parts = dict[str, Callable[[], object]]
"""A variant's parts by name ("forward", "forward_backward"), each one call of it."""


def part_rates(variants: dict[str, Parts], runs: int, calls: int) -> dict[str, dict[str, float]]:
    """Median calls/s of every part of every variant over `runs` runs; in each run every part of
    every variant in turn makes one untimed call, then `calls` timed ones."""
    rates: dict[str, dict[str, list[float]]] = {name: {part: [] for part in parts} for name, parts in variants.items()}
    for _ in range(runs):
        for name, parts in variants.items():
            for part, call in parts.items():
                call()  # warm-up
                start = time.perf_counter()
                for _ in range(calls):
                    call()
                rates[name][part].append(calls / (time.perf_counter() - start))
    return {name: {part: statistics.median(v) for part, v in parts.items()} for name, parts in rates.items()}


def report(rates: dict[str, dict[str, float]], reference: str, candidate: str, ratio_key: str, threads: int,
           **extra: object) -> str:
    """JSON of the medians and of the candidate's ratio to the reference, part by part."""
    return json.dumps({
        "threads": threads, "load_average": os.getloadavg()[0], **extra,
        "calls_per_s": {name: {part: round(v, 1) for part, v in parts.items()} for name, parts in rates.items()},
        ratio_key: {part: round(rates[candidate][part] / rates[reference][part], 2) for part in rates[reference]},
    }, indent=2)
