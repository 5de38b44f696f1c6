"""The trust region of the design search: a learned critic is trusted near its data, not in the
corners it extrapolates to, so the search stays near the stored designs of a graph.

- Distance (`nearest_distance`): to the nearest stored design, the RMS over parameters in
  normalised [-1, 1] units. Inside the search only the free parameters count (a pin moves
  every design alike, so it is no step away from the data).
- Penalty (`trust_penalty`): TRUST_PENALTY standard deviations of the scores per unit of
  distance beyond the radius; the standard deviation is that of the start swarm's scores
  (`penalty_scale`), so the penalty means the same for scores near 0.1 as near 1,000.
- Start (`swarm_start`): the stored designs themselves, then random designs near them
  (`near_stored`), the same draw that `verify --controls-from near-data` makes its
  controls with (`near_data_designs`).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.trust import FAR_FROM_DATA
from sgmorph.morphology import DesignSpace, Morphology
from sgmorph.store import Store

TRUST_PENALTY = 100.0
"""Score lost per unit of distance beyond the trust radius, in standard deviations of the start
swarm's scores: 10 of them at 0.1 beyond, far more than designs differ within the region, so
the search keeps inside unless no stored design is near."""


def nearest_distance(space: DesignSpace, designs: np.ndarray, stored: np.ndarray,
                     free: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For designs [P, dim] (raw values): the distance to the nearest of the stored designs
    [M, dim] and its index, the distance the RMS over parameters (those indexed by `free`, all
    by default) in normalised [-1, 1] units."""
    unit = space.normalise(np.asarray(designs, dtype=np.float64).reshape(-1, space.dim))
    known = space.normalise(np.asarray(stored, dtype=np.float64).reshape(-1, space.dim))
    if free is not None:
        unit, known = unit[:, free], known[:, free]
    distance = np.sqrt(np.mean((unit[:, None, :] - known[None, :, :]) ** 2, axis=-1))
    return distance.min(axis=1), distance.argmin(axis=1)


def data_support(store: Store, morphology: Morphology, design: np.ndarray) -> dict[str, Any]:
    """How much stored experience backs a design: episodes and designs of its graph, and the
    nearest stored design of the graph (distance over all parameters, pinned ones included)."""
    stored = store.designs(morphology.family, morphology.id)
    support: dict[str, Any] = {"episodes": sum(int(r["episodes"]) for r in stored), "designs": len(stored),
                               "nearest": None}
    if stored:
        distance, k = nearest_distance(morphology.design_space, np.asarray(design)[None],
                                       np.array([r["design"] for r in stored]))
        support["nearest"] = {"design_id": stored[int(k[0])]["design_id"], "distance": float(distance[0]),
                              "episodes": int(stored[int(k[0])]["episodes"])}
    return support


def far_from_data(support: dict[str, Any]) -> bool:
    """Whether a design is farther than FAR_FROM_DATA from every stored design of its graph."""
    nearest = support.get("nearest")
    return nearest is None or nearest["distance"] > FAR_FROM_DATA


def penalty_scale(scores: np.ndarray) -> float:
    """The unit of the trust penalty: the standard deviation of the scores (of the start swarm),
    else their mean magnitude where they are all equal, else 1."""
    s = np.asarray(scores, dtype=np.float64)
    return float(np.std(s)) or float(np.mean(np.abs(s))) or 1.0


def trust_penalty(distance: np.ndarray, radius: float, scale: float = 1.0) -> np.ndarray:
    """What the search subtracts from a design's score for leaving the trust region: TRUST_PENALTY
    times `scale` (penalty_scale) per unit of distance beyond `radius` (0 inside)."""
    return TRUST_PENALTY * scale * np.maximum(0.0, np.asarray(distance) - radius)


def within_trust_region(objective: Callable[[np.ndarray], np.ndarray], pinned: PinnedSpace, stored: np.ndarray,
                        radius: float, scale: float) -> Callable[[np.ndarray], np.ndarray]:
    """The score the search maximises in a trust region: the objective less trust_penalty of each
    design's distance to the nearest stored design over the free parameters of `pinned`."""
    def score(designs: np.ndarray) -> np.ndarray:
        distance, _ = nearest_distance(pinned.space, designs, stored, pinned.free)
        return objective(designs) - trust_penalty(distance, radius, scale)

    return score


def near_stored(centres: np.ndarray, radius: float, rng: np.random.Generator) -> np.ndarray:
    """Random designs near given ones (normalised units, [P, d]): each coordinate moved by uniform
    noise of up to `radius` and kept in [-1, 1], so each lies within `radius` of its centre."""
    return np.clip(centres + rng.uniform(-radius, radius, centres.shape), -1.0, 1.0)


def swarm_start(pinned: PinnedSpace, stored: np.ndarray, particles: int, radius: float, seed: int) -> np.ndarray | None:
    """The initial swarm of a trust-region search, free parameters in [-1, 1]: the stored designs
    (as many as there are particles), then near_stored of the stored designs in turn. The search
    therefore starts inside the region and ends no worse than the best stored design."""
    if len(stored) == 0 or pinned.num_free == 0:
        return None
    rng = np.random.default_rng(seed)
    unit = pinned.unit(stored)
    exact = unit[:particles]
    noisy = near_stored(unit[np.arange(particles - len(exact)) % len(unit)], radius, rng)
    return np.concatenate([exact, noisy])


def near_data_designs(space: DesignSpace, stored: np.ndarray, count: int, radius: float,
                      rng: np.random.Generator) -> list[np.ndarray]:
    """`count` random designs (raw values), each near_stored of a random one of the stored designs
    [M, dim]: what a lab would build next without advice (`verify --controls-from near-data`)."""
    unit = space.normalise(np.asarray(stored, dtype=np.float64).reshape(-1, space.dim))
    centres = unit[rng.integers(0, len(unit), size=count)]
    return list(space.denormalise(near_stored(centres, radius, rng)))
