"""Shared pieces of the store benchmarks: synthetic 6-DoF episodes and median timing."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from sgmorph.morphology import Morphology, get_morphology
from sgmorph.store import Episode, Store

HC6 = get_morphology("halfcheetah", "hc6")


def episodes(morphology: Morphology, count: int, steps: int, seed: int) -> list[Episode]:
    """`count` episodes of `steps` transitions with random float32 values (shapes of `morphology`)."""
    rng = np.random.default_rng(seed)
    n = morphology.dof
    out = []
    for _ in range(count):
        f = lambda *s: rng.standard_normal(s, dtype=np.float32)  # noqa: E731
        trunc = np.zeros(steps, bool)
        trunc[-1] = True
        out.append(Episode(f(steps, 5), f(steps, n, 2), f(steps, n), f(steps), f(steps, 5), f(steps, n, 2),
                           np.zeros(steps, bool), trunc, seed=int(rng.integers(1 << 30))))
    return out


def fill(store: Store, morphology: Morphology, designs: int, per_design: int, steps: int, batch: int) -> None:
    """Write `designs` random designs × `per_design` episodes, `batch` episodes per file."""
    for d in range(designs):
        design = morphology.design_space.sample(seed=d)
        for start in range(0, per_design, batch):
            store.write_episodes(morphology, design, episodes(morphology, min(batch, per_design - start), steps, d))


def scratch_folder() -> Path:
    """A new temporary folder for a benchmark's stores (removed by the benchmark at its end)."""
    return Path(tempfile.mkdtemp(prefix="sgmorph-bench-"))


def filled_store(root: Path, transitions: int, per_design: int) -> Store:
    """The store `root` filled with at least `transitions` hc6 transitions: 600-step episodes,
    `per_design` of them per random design, in one file."""
    designs = -(-transitions // (600 * per_design))
    fill(Store(root), HC6, designs, per_design, 600, per_design)
    return Store(root)


def median_time(fn: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """Median and all wall-clock times of `repeats` calls of fn."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times
