"""The controls of a check: what a lab would build instead of a proposal (`verify --controls-from`).

- "uniform": random designs over the whole design box of the graph (`uniform_designs`).
- "near-data": random designs within the trust radius of a random stored design of the graph,
  the draw the trust-region search starts its swarm with (sgmorph.design.region).
- "best-stored": the graph's best stored design, rebuilt: ranked by evaluation return where
  the store holds evaluation episodes of the graph, else by the best return of its training
  episodes (sgmorph.measures); `BestStored.ranked_by` says which.

Every draw is seeded by (control seed, graph), so each proposal of a graph has the same
controls, and so has every check with the same seed and store.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from sgmorph.design.region import near_data_designs
from sgmorph.design.request import CONTROL_ARMS
from sgmorph.errors import SgmorphError
from sgmorph.morphology import Morphology

PROPOSAL = "proposal"
"""The source of a proposed design (where a control's source is its arm)."""


class ControlError(SgmorphError):
    """A control arm cannot be drawn: an unknown arm, or a graph without stored designs."""


def parse_arms(items: list[str]) -> tuple[str, ...]:
    """--controls-from values (repeatable, or comma lists) -> the arms, in CONTROL_ARMS order."""
    named = {a.strip() for item in items for a in item.split(",") if a.strip()}
    unknown = sorted(named - set(CONTROL_ARMS))
    if unknown or not named:
        raise ControlError(f"--controls-from takes {', '.join(CONTROL_ARMS)} (one or more), "
                           f"not {', '.join(unknown) or 'nothing'}")
    return tuple(a for a in CONTROL_ARMS if a in named)


def _rng(morphology: Morphology, control_seed: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng([control_seed, zlib.crc32(morphology.id.encode()), *stream])


def uniform_designs(morphology: Morphology, count: int, control_seed: int) -> list[np.ndarray]:
    """`count` uniform random designs of the graph (the "uniform" arm)."""
    rng = _rng(morphology, control_seed)
    return [morphology.design_space.sample(seed=rng) for _ in range(count)]


def near_data_controls(morphology: Morphology, stored: list[dict[str, Any]], count: int, radius: float,
                       control_seed: int) -> list[np.ndarray]:
    """`count` designs near random stored designs of the graph (store.designs rows; the
    "near-data" arm)."""
    if not stored:
        raise ControlError(f"--controls-from near-data: the store holds no design of {morphology.family}/"
                           f"{morphology.id} to draw near")
    designs = np.array([r["design"] for r in stored], dtype=np.float64)
    return near_data_designs(morphology.design_space, designs, count, radius, _rng(morphology, control_seed, 1))


@dataclass(frozen=True)
class BestStored:
    """The best stored design of a graph and what ranked it."""

    morphology: str
    design_id: str
    design: tuple[float, ...]
    ranked_by: str
    """"evaluation_return" or "best_training_return"."""
    value: float

    def to_json(self) -> dict[str, Any]:
        return {"morphology": self.morphology, "design_id": self.design_id, "ranked_by": self.ranked_by,
                "value": self.value}


def best_stored(morphology: Morphology, stored: list[dict[str, Any]]) -> BestStored:
    """The graph's best stored design (store.designs rows): by evaluation return where any of them
    has one, else by the best return of its training episodes; ties go to the smaller design id."""
    evaluated = [r for r in stored if r.get("evaluation_return") is not None]
    rows, key = (evaluated, "evaluation_return") if evaluated else (
        [r for r in stored if r.get("best_return") is not None], "best_return")
    if not rows:
        raise ControlError(f"--controls-from best-stored: the store holds no design of {morphology.family}/"
                           f"{morphology.id} with episodes to rank")
    best = min(rows, key=lambda r: (-float(r[key]), str(r["design_id"])))
    return BestStored(morphology.id, str(best["design_id"]), tuple(float(v) for v in best["design"]),
                      "evaluation_return" if evaluated else "best_training_return", float(best[key]))
