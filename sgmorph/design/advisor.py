"""`propose`: optimise a design for every candidate graph, rank them, select the next robot
(paper, section "Morphology Optimization" and Algorithm 1, line "Find design parameters").

    proposal = propose(store, "halfcheetah", top=3)      # latest generalist of the family
    proposal.rows()                                      # JSON rows, best first (DESIGN.md)

For each graph G of the pool: start states s0 from the stored episodes of G (a seeded
random subset of at most `start_states`), PSO of o(ξ, G) (Eq. mopt) over the free design
parameters, then the best design's score and twin disagreement. The triples (G, ξ, o) are
ranked best first and one is selected, greedily or by rank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from sgmorph.design.generalist import find_generalist
from sgmorph.design.objective import DEFAULT_CHUNK, GeneralistNets, Objective, search_precision
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOResult, optimise_design
from sgmorph.design.selection import SelectMode, rank_order, select_rank
from sgmorph.errors import AdvisorError, StoreError
from sgmorph.morphology import Morphology, load_family
from sgmorph.rl.models import load_generalist, model_folder

DEFAULT_START_STATES = 32
"""Start states per graph in the objective (a seeded random subset of the stored ones)."""

Progress = Callable[[str, int, int], None]
"""progress(morphology id, PSO iterations done, PSO iterations in all) after every iteration."""


@dataclass(frozen=True)
class Candidate:
    """One graph of the pool with its optimised design."""

    morphology: Morphology
    design: np.ndarray
    score: float
    uncertainty: float
    episodes: int
    designs: int
    search: PSOResult

    def row(self, rank: int) -> dict[str, Any]:
        """The JSON row of DESIGN.md (`propose --json`), without the model."""
        m = self.morphology
        return {
            "rank": rank,
            "env": m.family,
            "morphology": m.id,
            "dof": m.dof,
            "design": [float(v) for v in self.design],
            "params": m.design_space.as_dict(self.design),
            "score": float(self.score),
            "uncertainty": float(self.uncertainty),
            "experience": {"episodes": self.episodes, "designs": self.designs},
        }


@dataclass(frozen=True)
class Proposal:
    """The ranked candidates (best first), the selected rank and the model that scored them."""

    family: str
    model_id: str | None
    ranking: list[Candidate]
    selected: int
    proposal_set: str | None = None

    def rows(self, top: int | None = None) -> list[dict[str, Any]]:
        """JSON rows of the best `top` candidates (all by default), best first; the selected one
        is marked (and always included)."""
        keep = self.ranking if top is None else self.ranking[: max(top, 0)]
        ranks = list(range(1, len(keep) + 1))
        if self.selected not in ranks:
            ranks.append(self.selected)
        return [
            {**self.ranking[r - 1].row(r), "model": self.model_id, "selected": r == self.selected} for r in ranks
        ]


def parse_fixes(items: Sequence[str]) -> dict[str, float]:
    """`NAME=VALUE` strings (e.g. bthigh.length=0.4) -> {name: value}."""
    fixes: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip() or not math.isfinite(float(value)):
                raise ValueError
            fixes[name.strip()] = float(value)
        except ValueError:
            raise AdvisorError(f"--fix wants NAME=VALUE (e.g. bthigh.length=0.4), got {item!r}") from None
    return fixes


def candidate_pool(store: Any, family: str, graphs: Sequence[str] | None) -> list[Morphology]:
    """The graphs to rank: those named (each must have stored episodes), else every graph of
    the family with stored episodes."""
    fam = load_family(family)
    stored = {r["morphology"] for r in store.morphologies(family)}
    if graphs:
        pool = [fam.morphology(g) for g in graphs]
        empty = [m.id for m in pool if m.id not in stored]
        if empty:
            raise AdvisorError(
                f"no start states for {family}/{', '.join(empty)}: the store holds no episodes of "
                "that graph; collect some first (sgmorph collect)"
            )
        return pool
    pool = [m for m in fam.morphologies if m.id in stored]
    if not pool:
        raise AdvisorError(f"the store holds no episodes of {family}: no graph has start states")
    return pool


def pinned_spaces(pool: Sequence[Morphology], fixes: dict[str, float]) -> list[PinnedSpace]:
    """Per graph the pins it has; a pin that no graph of the pool has is an error."""
    for name in fixes:
        if not any(name in m.design_space.names for m in pool):
            raise AdvisorError(f"--fix {name}: no candidate graph has a parameter of that name")
    return [
        PinnedSpace(m.design_space, {n: v for n, v in fixes.items() if n in m.design_space.names}) for m in pool
    ]


def sample_start_states(store: Any, morphology: Morphology, limit: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """At most `limit` stored start states of the graph (seeded random subset)."""
    try:
        s0_global, s0_nodes = store.start_states(morphology.family, morphology.id)
    except StoreError as exc:
        raise AdvisorError(f"no start states for {morphology.family}/{morphology.id}: {exc}") from None
    if s0_global.shape[0] > limit:
        keep = torch.from_numpy(np.sort(np.random.default_rng(seed).choice(s0_global.shape[0], limit, replace=False)))
        s0_global, s0_nodes = s0_global[keep], s0_nodes[keep]
    return s0_global, s0_nodes


def optimise_pool(
    generalist: GeneralistNets,
    store: Any,
    pool: Sequence[Morphology],
    fixes: dict[str, float] | None = None,
    particles: int = 80,
    pso_iters: int = 50,
    start_states: int = DEFAULT_START_STATES,
    seed: int = 0,
    chunk_transitions: int = DEFAULT_CHUNK,
    precision: str | None = None,
    progress: Progress | None = None,
) -> list[Candidate]:
    """PSO per graph of the pool (objective in `precision`, default search_precision()); the
    candidates, scored in float32, ranked best first."""
    precision = search_precision(precision)
    experience = {r["morphology"]: r for r in store.morphologies(pool[0].family)} if pool else {}
    candidates = []
    for k, (morphology, pinned) in enumerate(zip(pool, pinned_spaces(pool, fixes or {}))):
        s0_global, s0_nodes = sample_start_states(store, morphology, start_states, seed + k)
        objective = Objective(generalist, morphology, s0_global, s0_nodes, chunk_transitions)
        search_objective = Objective(generalist, morphology, s0_global, s0_nodes, chunk_transitions, precision)

        def tick(i: int, best: float, mid: str = morphology.id) -> None:
            if progress is not None:
                progress(mid, i + 1, pso_iters)

        search = optimise_design(search_objective, pinned, particles, pso_iters, seed + k, tick)
        values = objective.evaluate(search.design[None])
        info = experience.get(morphology.id, {})
        candidates.append(
            Candidate(
                morphology=morphology,
                design=search.design,
                score=float(values.score[0]),
                uncertainty=float(values.uncertainty[0]),
                episodes=int(info.get("episodes", 0)),
                designs=int(info.get("designs", 0)),
                search=search,
            )
        )
    return [candidates[i] for i in rank_order([c.score for c in candidates])]


def propose(
    store: Any,
    family: str | None = None,
    top: int = 1,
    select: SelectMode = "greedy",
    fixes: dict[str, float] | None = None,
    graphs: Sequence[str] | None = None,
    model_id: str | None = None,
    particles: int = 80,
    pso_iters: int = 50,
    start_states: int = DEFAULT_START_STATES,
    seed: int = 0,
    precision: str | None = None,
    record: bool = True,
    progress: Progress | None = None,
) -> Proposal:
    """Rank the candidate graphs of a family by their PSO-optimised objective and select one.

    The generalist is the latest registered for the family (or `model_id`); with record=True
    the rows of the best `top` candidates are appended to the store's `proposals`.
    """
    if top < 1:
        raise AdvisorError("--top must be at least 1")
    if particles < 1 or pso_iters < 1 or start_states < 1:
        raise AdvisorError("--particles, --pso-iters and --start-states must be at least 1")
    model = find_generalist(store, family, model_id)
    family = family or str(model["family"])
    pool = candidate_pool(store, family, graphs)
    generalist, _ = load_generalist(model_folder(store, model), morphology=pool[0])
    ranking = optimise_pool(generalist, store, pool, fixes, particles, pso_iters, start_states, seed,
                            precision=precision, progress=progress)
    selected = select_rank(len(ranking), select, np.random.default_rng(seed))
    proposal = Proposal(family, str(model["model_id"]), ranking, selected)
    if not record:
        return proposal
    snapshot = store.snapshot()
    rows = []
    for row in proposal.rows(top):
        row["family"], row["model_id"] = row.pop("env"), row.pop("model")
        rows.append({**row, "snapshot": snapshot, "selection": select, "precision": search_precision(precision)})
    return Proposal(family, proposal.model_id, ranking, selected, store.append_proposals(rows))


def map_design_space(
    store: Any,
    family: str,
    morphology_id: str,
    out: str | Path,
    model_id: str | None = None,
    particles: int = 80,
    pso_iters: int = 10,
    start_states: int = DEFAULT_START_STATES,
    resolution: int = 60,
    seed: int = 0,
    precision: str | None = None,
    progress: Progress | None = None,
) -> Path:
    """`landscape`: the objective of one graph over the PCA plane of its stored designs and the
    particles of a PSO run, written as a PNG (paper, Appendix "Visualizing the Performance of
    the Design Space")."""
    from sgmorph.outputs import png_path
    from sgmorph.report.landscape import design_landscape, plot_landscape

    out = png_path(out)  # a bad file name fails before the search
    model = find_generalist(store, family, model_id)
    (morphology,) = candidate_pool(store, family, [morphology_id])
    generalist, _ = load_generalist(model_folder(store, model), morphology=morphology)
    (best,) = optimise_pool(
        generalist, store, [morphology], None, particles, pso_iters, start_states, seed, precision=precision,
        progress=progress,
    )
    stored = np.array([r["design"] for r in store.designs(family, morphology_id)], dtype=np.float64)
    land = design_landscape(
        Objective(generalist, morphology, *sample_start_states(store, morphology, start_states, seed),
                  precision=search_precision(precision)),
        morphology.design_space,
        {"PSO particles": best.search.evaluated, "stored designs": stored},
        best.design,
        f"{family}/{morphology_id}: predicted performance o(ξ, G)\nmodel {model['model_id']}",
        resolution,
    )
    return plot_landscape(land, out)
