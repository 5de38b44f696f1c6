"""Particle swarm optimisation of the design objective per graph (paper, Appendix
"Continuous Design Optimization": PSO, 80 particles, 50 iterations).

The swarm lives in the normalised space [-1, 1]^free of the free design parameters and
uses pyswarms' global-best PSO (Star topology, the options of the authors' Coadaptation
code: c1 0.5, c2 0.3, w 0.9). A particle that leaves the box is handled by `boundary`:
reflective (the default: it bounces back inside), periodic (the authors' code: it wraps to
the other bound, so an overshoot past long limbs lands on short ones) or nearest (it stops
at the bound). The swarm starts uniformly in the box, or at given positions (`start`: the
advisor starts it around the stored designs when it searches a trust region). The loop is pyswarms' backend, run
here rather than through `GlobalBestPSO.optimize` because that class (and importing
pyswarms at all) configures the root logger and opens `report.log` in the working folder;
`_pyswarms` keeps that from happening. Every iteration scores the whole swarm with one
batched objective call; pyswarms draws its random numbers from NumPy's global generator,
which is seeded for the run and restored afterwards.
"""

from __future__ import annotations

import contextlib
import logging.config
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from sgmorph.config import DEFAULT_BOUNDARY, DEFAULT_PARTICLES, DEFAULT_PSO_ITERS, PSO_BOUNDARIES
from sgmorph.design.pinning import PinnedSpace

PSO_OPTIONS = {"c1": 0.5, "c2": 0.3, "w": 0.9}
"""Cognitive, social and inertia weights (Coadaptation's PSO_batch)."""


@dataclass(frozen=True)
class PSOSettings:
    """The settings of one PSO run."""

    particles: int = DEFAULT_PARTICLES
    iterations: int = DEFAULT_PSO_ITERS
    seed: int = 0
    boundary: str = DEFAULT_BOUNDARY
    """What a particle that leaves the box does: reflective, periodic or nearest (module docstring)."""

    def __post_init__(self) -> None:
        if self.particles < 1 or self.iterations < 1:
            raise ValueError("PSO needs at least one particle and one iteration")
        if self.boundary not in PSO_BOUNDARIES:
            raise ValueError(f"PSO boundary must be one of {', '.join(PSO_BOUNDARIES)}, not {self.boundary!r}")


@dataclass(frozen=True)
class PSOResult:
    """Best design found and every evaluated particle (for the design-space map)."""

    design: np.ndarray
    """[dim] best design (raw values)."""
    score: float
    evaluated: np.ndarray
    """[iterations * particles, dim] designs evaluated, in order."""
    scores: np.ndarray
    """[iterations * particles] their scores."""


@contextlib.contextmanager
def _pyswarms(boundary: str) -> Iterator[dict[str, Any]]:
    """pyswarms' backend pieces, imported and built while `logging.config.dictConfig` is a no-op
    (pyswarms' Reporter would otherwise reconfigure logging and create ./report.log)."""
    original = logging.config.dictConfig
    logging.config.dictConfig = lambda config: None
    try:
        from pyswarms.backend import operators
        from pyswarms.backend.generators import create_swarm
        from pyswarms.backend.handlers import BoundaryHandler, VelocityHandler
        from pyswarms.backend.topology import Star

        yield {
            "operators": operators,
            "create_swarm": create_swarm,
            "topology": Star(),
            "boundary": BoundaryHandler(strategy=boundary),
            "velocity": VelocityHandler(strategy="unmodified"),
        }
    finally:
        logging.config.dictConfig = original


@contextlib.contextmanager
def _seeded_numpy(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator (pyswarms uses it) and restore its state afterwards."""
    state = np.random.get_state()
    np.random.seed(seed % 2**32)
    try:
        yield
    finally:
        np.random.set_state(state)


def pso_maximise(f: Callable[[np.ndarray], np.ndarray], dim: int, settings: PSOSettings = PSOSettings(),
                 on_iteration: Callable[[int, float], None] | None = None,
                 start: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Maximise f over [-1, 1]^dim; f maps positions [particles, dim] to values [particles].
    `start` [particles, dim], if given, is the initial swarm (else uniform in the box).

    Returns (best position [dim], best value, positions [iterations, particles, dim],
    values [iterations, particles]). on_iteration(i, best) is called after each iteration.
    """
    particles, iterations = settings.particles, settings.iterations
    bounds = (-np.ones(dim), np.ones(dim))
    positions = np.empty((iterations, particles, dim))
    values = np.empty((iterations, particles))
    with _seeded_numpy(settings.seed), _pyswarms(settings.boundary) as ps:
        ops = ps["operators"]
        top, bh, vh = ps["topology"], ps["boundary"], ps["velocity"]
        init = None if start is None else np.clip(np.asarray(start, dtype=np.float64).reshape(particles, dim), -1, 1)
        swarm = ps["create_swarm"](n_particles=particles, dimensions=dim, options=dict(PSO_OPTIONS), bounds=bounds,
                                   init_pos=init)
        bh.memory = vh.memory = swarm.position
        swarm.pbest_cost = np.full(particles, np.inf)
        for i in range(iterations):
            positions[i] = swarm.position
            values[i] = np.asarray(f(swarm.position), dtype=np.float64)
            swarm.current_cost = -values[i]  # pyswarms minimises
            swarm.pbest_pos, swarm.pbest_cost = ops.compute_pbest(swarm)
            swarm.best_pos, swarm.best_cost = top.compute_gbest(swarm)
            if on_iteration is not None:
                on_iteration(i, float(-swarm.best_cost))
            swarm.velocity = top.compute_velocity(swarm, None, vh, bounds)
            swarm.position = top.compute_position(swarm, bounds, bh)
    best = int(np.argmin(swarm.pbest_cost))
    return swarm.pbest_pos[best].copy(), float(-swarm.pbest_cost[best]), positions, values


def optimise_design(objective: Callable[[np.ndarray], np.ndarray], pinned: PinnedSpace,
                    settings: PSOSettings = PSOSettings(), on_iteration: Callable[[int, float], None] | None = None,
                    start: np.ndarray | None = None) -> PSOResult:
    """PSO of objective(designs [P, dim]) -> scores [P] over the free parameters of `pinned`,
    from `start` (free parameters in [-1, 1], [particles, free]) if given.

    With every parameter pinned there is nothing to search: the one design is scored.
    """
    if pinned.num_free == 0:
        design = pinned.designs(np.zeros((1, 0)))
        score = np.asarray(objective(design), dtype=np.float64)
        return PSOResult(design[0], float(score[0]), design, score)
    best, score, positions, values = pso_maximise(lambda unit: objective(pinned.designs(unit)), pinned.num_free,
                                                  settings, on_iteration, start)
    evaluated = pinned.designs(positions.reshape(-1, pinned.num_free))
    return PSOResult(pinned.designs(best[None])[0], score, evaluated, values.reshape(-1))
