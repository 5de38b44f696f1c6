"""The advisor's search settings: how `propose`, `score`, `landscape` and a co-adaptation run
score and search designs; a proposal set records them, and `verify` scores with them again."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sgmorph.config import (
    ADVISORS, DEFAULT_ADVISOR, DEFAULT_BOUNDARY, DEFAULT_GAP_PENALTY, DEFAULT_MIN_EVALUATIONS, DEFAULT_OBJECTIVE_STATES,
    DEFAULT_PARTICLES, DEFAULT_PSO_ITERS, DEFAULT_START_STATES, DEFAULT_TRAINING_LABELS, DEFAULT_TRUST_RADIUS,
    DEFAULT_TWIN, OBJECTIVE_STATES, PSO_BOUNDARIES, TWIN_REDUCTIONS, DEFAULT_SCORE_HEAD, SCORE_HEADS,
)
from sgmorph.design.pso import PSOSettings
from sgmorph.errors import AdvisorError


@dataclass(frozen=True)
class SearchSettings:
    """How the advisor scores and searches designs (propose, score, landscape, coadapt)."""

    particles: int = DEFAULT_PARTICLES
    pso_iters: int = DEFAULT_PSO_ITERS
    start_states: int = DEFAULT_START_STATES
    """States per graph in the objective (a seeded random subset of the stored ones)."""
    states: str = DEFAULT_OBJECTIVE_STATES
    twin: str = DEFAULT_TWIN
    head: str = DEFAULT_SCORE_HEAD
    """q (the twin critic) or mc (the design head of a generalist trained with graph_sac.mc_head)."""
    gap_penalty: float = DEFAULT_GAP_PENALTY
    trust_radius: float = DEFAULT_TRUST_RADIUS
    """0 or below: search the whole design space."""
    boundary: str = DEFAULT_BOUNDARY
    seed: int = 0
    """Seed of PSO (graph k uses seed + k), of the state subset and of rank selection."""
    precision: str | None = None
    """Hidden products of the search (sgmorph.design.objective.search_precision); scores are float32."""
    min_episodes: int = DEFAULT_MIN_EVALUATIONS
    """Evaluation episodes a stored design needs to count in the calibration."""
    advisor: str = DEFAULT_ADVISOR
    """Who ranks the pool: q (the generalist's score searched by PSO), gp, hybrid or auto
    (sgmorph.design.learned)."""
    training_labels: bool = DEFAULT_TRAINING_LABELS
    """gp, hybrid, auto: label designs without evaluation episodes by their training episodes."""

    def __post_init__(self) -> None:
        if min(self.particles, self.pso_iters, self.start_states, self.min_episodes) < 1:
            raise AdvisorError("--particles, --pso-iters, --start-states and --min-episodes must be at least 1")
        for value, allowed, option in ((self.states, OBJECTIVE_STATES, "--states"), (self.twin, TWIN_REDUCTIONS, "--twin"),
                                       (self.head, SCORE_HEADS, "--head"),
                                       (self.boundary, PSO_BOUNDARIES, "--boundary"), (self.advisor, ADVISORS, "--advisor")):
            if value not in allowed:
                raise AdvisorError(f"{option} must be one of {', '.join(allowed)}, not {value!r}")
        if not self.gap_penalty >= 0 or not math.isfinite(self.gap_penalty):
            raise AdvisorError(f"--gap-penalty must be a finite number ≥ 0, got {self.gap_penalty}")

    @property
    def trust_region(self) -> bool:
        return self.trust_radius > 0

    def pso(self, graph: int) -> PSOSettings:
        """The PSO of the graph-th candidate graph (seeded seed + graph)."""
        return PSOSettings(self.particles, self.pso_iters, self.seed + graph, self.boundary)

    def to_json(self) -> dict[str, Any]:
        return {"states": self.states, "start_states": self.start_states, "twin": self.twin, "head": self.head,
                "gap_penalty": self.gap_penalty, "trust_radius": self.trust_radius if self.trust_region else None,
                "boundary": self.boundary, "particles": self.particles, "pso_iters": self.pso_iters, "seed": self.seed,
                "advisor": self.advisor, "training_labels": self.training_labels}

    @classmethod
    def scoring(cls, recorded: dict[str, Any] | None) -> "SearchSettings":
        """The settings that score designs as a recorded proposal set was scored (its `search`
        record; the defaults for a set recorded without one)."""
        r = recorded or {}
        return cls(start_states=int(r.get("start_states", DEFAULT_START_STATES)),
                   states=str(r.get("states", DEFAULT_OBJECTIVE_STATES)), twin=str(r.get("twin", DEFAULT_TWIN)),
                   head=str(r.get("head", DEFAULT_SCORE_HEAD)),
                   gap_penalty=float(r.get("gap_penalty", DEFAULT_GAP_PENALTY)), seed=int(r.get("seed", 0)))
