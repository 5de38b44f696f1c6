"""`propose --advisor`: which advisor ranks the pool, and the GP advisors' search (the one
dispatch point of sgmorph.design.advisor.propose).

`q` is the generalist's score searched by PSO (sgmorph.design.advisor.optimise_pool). `gp`
and `hybrid` fit a GP per graph to its labels (sgmorph.design.gp, sgmorph.store.labels) and
pick the graph's design by qLogNoisyExpectedImprovement among CANDIDATES designs drawn inside
the trust region (each stored design's free parameters plus uniform noise of up to the
radius per parameter, so within RMS distance r of it: swarm_start), the whole design space
without one. The graphs are then ranked by the GP's predicted evaluation return of their
design, which is comparable across graphs, as the score of another advisor is not: so `auto`
picks one advisor for the whole pool, by the fewest labels of any of its graphs
(sgmorph.design.gp.auto_advisor).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from sgmorph.design.advisor import Progress, optimise_pool, pinned_spaces
from sgmorph.design.records import Candidate
from sgmorph.design.region import data_support, swarm_start
from sgmorph.design.settings import SearchSettings
from sgmorph.config import ADVISORS
from sgmorph.design.gp import AUTO_LABELS, MIN_LABELS, auto_advisor, fit_labels
from sgmorph.design.objective import Objective
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOResult
from sgmorph.design.selection import rank_order
from sgmorph.errors import AdvisorError
from sgmorph.morphology import Morphology
from sgmorph.store import Store

CANDIDATES = 1024
"""Designs per graph among which the GP advisors' acquisition picks."""
FEW_DESIGNS = 5
"""Below this many stored designs per graph the generalist's advice is starved of data: with 4
designs per graph its score ranks the designs of a graph at Kendall τ-b +0.22 [+0.00, +0.43]
on the held-out stores of the labelled-design benchmark, and with 2 at −0.01 [−0.30, +0.32]
on a tuning store (docs/advisor.md)."""


BENCHMARK_TAU = {"q": {4: (0.22, 0.00, 0.43)},
                 "gp": {2: (0.09, -0.09, 0.26), 4: (0.15, -0.03, 0.33), 8: (0.28, 0.10, 0.45), 11: (0.34, 0.14, 0.50)},
                 "hybrid": {2: (0.13, -0.08, 0.33), 4: (0.17, -0.05, 0.38), 8: (0.30, 0.13, 0.46),
                            11: (0.39, 0.19, 0.57)}}
"""What the labelled-design benchmark measured on its held-out stores b20 and b21 (docs/advisor.md,
the rows of the rebuild): per advisor and designs (q: stored designs) or labels per graph, the
within-graph Kendall τ-b of its score against held-out evaluation returns and its 95 % interval."""


ROUNDS_NEAR_DATA = {"q": {4: (0.70, 0.54, 0.83, 84), 5: (0.60, 0.43, 0.74, 84), 6: (0.71, 0.52, 0.85, 84)},
                    "gp": {4: (0.79, 0.64, 0.87, 84), 5: (0.82, 0.67, 0.92, 84), 6: (0.85, 0.69, 0.93, 84)},
                    "hybrid": {4: (0.82, 0.67, 0.90, 84), 5: (0.85, 0.68, 0.93, 84), 6: (0.77, 0.60, 0.89, 84)}}
"""What the rounds on the benchmark's tuning stores b10–b12 measured (docs/advisor.md, "Rounds"):
per advisor and stored designs (q) or labels (gp, hybrid; auto was hybrid there) per graph when
it proposed, the win rate of its proposals against near-data controls, its 95 % interval by
proposal, and the pairs."""


def measured(advisor: str, per_graph: int) -> dict[str, Any] | None:
    """The benchmark's row nearest below `per_graph` designs (q) or labels (gp, hybrid) per graph
    for `advisor` (BENCHMARK_TAU), with the rounds' win rate for that much data where they had it
    (ROUNDS_NEAR_DATA, else null), or None when the benchmark measured none that small."""
    rows = {n: v for n, v in BENCHMARK_TAU.get(advisor, {}).items() if n <= per_graph}
    if not rows:
        return None
    n = max(rows)
    tau, low, high = rows[n]
    rounds = {k: v for k, v in ROUNDS_NEAR_DATA.get(advisor, {}).items() if k <= per_graph}
    won = None
    if rounds:
        k = max(rounds)
        rate, lo, hi, pairs = rounds[k]
        won = {"per_graph": k, "near_data_win_rate": rate, "near_data_win_rate_interval": [lo, hi], "pairs": pairs,
               "stores": "tuning (b10, b11, b12)"}
    return {"per_graph": n, "kendall_tau_b": tau, "kendall_tau_b_interval": [low, high], "rounds": won,
            "where": "docs/advisor.md"}


@dataclass(frozen=True)
class GraphData:
    """How much a graph of the pool had to learn from."""

    morphology: str
    designs: int
    labels: int

    def to_json(self) -> dict[str, Any]:
        return {"morphology": self.morphology, "designs": self.designs, "labels": self.labels}


@dataclass(frozen=True)
class Advice:
    """Which advisor ranked the pool (`used`; `requested` may be auto), and the data it had."""

    requested: str
    used: str
    graphs: tuple[GraphData, ...]
    training_labels: bool

    def short_of(self) -> list[GraphData]:
        """The graphs with too little data for the advisor used: fewer than FEW_DESIGNS stored
        designs for q, fewer labels than auto would ask of the advisor for gp and hybrid."""
        if self.used == "q":
            return [g for g in self.graphs if g.designs < FEW_DESIGNS]
        return [g for g in self.graphs if g.labels < AUTO_LABELS[self.used]]

    def note(self) -> str | None:
        """One line when the advice is starved of data, naming the round that feeds it; else None."""
        short = self.short_of()
        if not short:
            return None
        what = (f"fewer than {FEW_DESIGNS} stored designs" if self.used == "q"
                else f"fewer than {AUTO_LABELS[self.used]} labels (evaluated designs)")
        return (f"too little data: {', '.join(g.morphology for g in short)} "
                f"{'has' if len(short) == 1 else 'have'} {what}; the round that helps next: `sgmorph verify --keep` "
                "trains the newest proposal set and random designs of its graphs and adds their episodes and labels "
                "to the store")

    def measured(self) -> dict[str, Any] | None:
        """What the benchmark measured for this advisor with as much data as the poorest graph has."""
        fewest = min((g.designs if self.used == "q" else g.labels) for g in self.graphs)
        return measured(self.used, fewest)

    def to_json(self) -> dict[str, Any]:
        return {"requested": self.requested, "used": self.used, "training_labels": self.training_labels,
                "graphs": [g.to_json() for g in self.graphs], "enough_data": not self.short_of(),
                "note": self.note(), "measured": self.measured()}


def graph_labels(store: Store, morphology: Morphology, training: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A graph's labels as the GP reads them: designs [n, dim] normalised to [-1, 1] and their
    evaluation returns [n] (Store.labels; training=True adds training-episode labels)."""
    rows = store.labels(morphology.family, morphology.id, training=training)
    if not rows:
        return np.zeros((0, morphology.design_space.dim)), np.zeros(0)
    raw = np.array([r["design"] for r in rows], dtype=np.float64)
    return morphology.design_space.normalise(raw), np.array([r["evaluation_return"] for r in rows])


def candidate_designs(pinned: PinnedSpace, stored: np.ndarray, count: int, radius: float, seed: int) -> np.ndarray:
    """`count` raw designs to choose from: inside the trust region of the stored designs
    (swarm_start) when radius > 0 and there are some, else uniform over the free parameters."""
    if pinned.num_free == 0:
        return pinned.designs(np.zeros((1, 0)))
    start = swarm_start(pinned, stored, count, radius, seed) if radius > 0 else None
    if start is None:
        start = np.random.default_rng(seed).uniform(-1.0, 1.0, (count, pinned.num_free))
    return pinned.designs(start)


def rank_with(
    advisor: str,
    objectives: Sequence[Objective],
    store: Store,
    fixes: dict[str, float] | None = None,
    settings: SearchSettings = SearchSettings(),
    progress: Progress | None = None,
) -> tuple[list[Candidate], Advice]:
    """The pool's candidates ranked best first by `advisor` (one of ADVISORS), and the Advice
    saying which advisor that was and what data each graph had. AdvisorError when gp or
    hybrid is asked for and a graph has fewer than MIN_LABELS labels."""
    if advisor not in ADVISORS:
        raise AdvisorError(f"--advisor must be one of {', '.join(ADVISORS)}, not {advisor!r}")
    pool = [o.morphology for o in objectives]
    labels = [graph_labels(store, m, settings.training_labels) for m in pool]
    data = tuple(GraphData(m.id, len(store.designs(m.family, m.id)), len(y)) for m, (_, y) in zip(pool, labels))
    used = auto_advisor(min(g.labels for g in data)) if advisor == "auto" else advisor
    advice = Advice(advisor, used, data, settings.training_labels)
    if used == "q":
        return optimise_pool(objectives, store, fixes, settings, progress), advice
    starved = [g for g in data if g.labels < MIN_LABELS]
    if starved:
        raise AdvisorError(
            f"--advisor {used} needs at least {MIN_LABELS} labels (evaluated designs) per graph; "
            f"{', '.join(f'{g.morphology} has {g.labels}' for g in starved)}: evaluate designs first "
            "(`sgmorph verify --keep`), leave those graphs out (--graphs), or use --advisor auto")
    candidates = []
    for k, (objective, pinned, (unit, value)) in enumerate(zip(objectives, pinned_spaces(pool, fixes or {}), labels)):
        candidates.append(gp_candidate(used, objective, pinned, unit, value, store, settings, settings.seed + k))
        if progress is not None:
            progress(objective.morphology.id, 1, 1)
    return [candidates[i] for i in rank_order([c.score for c in candidates])], advice


def gp_candidate(advisor: str, objective: Objective, pinned: PinnedSpace, unit: np.ndarray, value: np.ndarray,
                 store: Store, settings: SearchSettings, seed: int) -> Candidate:
    """One graph's design by the GP advisor `advisor` (gp or hybrid) fitted to its labels (unit
    designs, values): the candidate that qLogNEI picks, scored by the GP's predicted evaluation
    return, its posterior sd as the uncertainty."""
    m = objective.morphology
    space = m.design_space
    stored = np.array([r["design"] for r in store.designs(m.family, m.id)], dtype=np.float64)
    raw = candidate_designs(pinned, stored, CANDIDATES, settings.trust_radius, seed)
    hybrid = advisor == "hybrid"
    critic = objective(raw) if hybrid else None
    model = fit_labels(unit, value, objective(space.denormalise(unit)) if hybrid else None, seed)
    (best,), _ = model.propose(space.normalise(raw), 1, seed, critic)
    mean, sd = model.predict(space.normalise(raw), critic)
    design = raw[best]
    search = PSOResult(design, float(mean[best]), raw, mean)
    return Candidate(m, design, float(mean[best]), float(sd[best]), data_support(store, m, design), search)
