"""`propose`: optimise a design for every candidate graph, rank them, select the next robot
(paper, section "Morphology Optimization" and Algorithm 1, line "Find design parameters").

    proposal = propose(store, "halfcheetah", top=3)      # latest generalist of the family
    proposal.rows()                                      # JSON rows, best first (DESIGN.md)

For each graph G of the pool: the states the objective averages over, from the stored
episodes of G (a seeded random subset of at most `start_states`; `states` says which:
step-0 states, states along stored trajectories, or both), PSO of o(ξ, G) (Eq. mopt) over
the free design parameters, then the best design's score and twin disagreement. The
triples (G, ξ, o) are ranked best first and one is selected, greedily or by rank. The
ranking comes with its in-sample calibration (sgmorph.design.calibration). `score` scores
given designs the same way, without a search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import torch

from sgmorph.config import DEFAULT_OBJECTIVE_STATES, OBJECTIVE_STATES
from sgmorph.design.calibration import DEFAULT_MIN_EPISODES, Calibration, calibrate
from sgmorph.design.generalist import find_generalist
from sgmorph.design.objective import GeneralistNets, Objective, search_precision
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOResult, optimise_design
from sgmorph.design.selection import SelectMode, rank_order, select_rank
from sgmorph.errors import AdvisorError, StoreError
from sgmorph.morphology import Morphology, find_family
from sgmorph.nn.device import CPU, to_device
from sgmorph.rl.models import load_generalist, model_folder

if TYPE_CHECKING:
    from sgmorph.report.landscape import Landscape

DEFAULT_START_STATES = 32
"""States per graph in the objective (a seeded random subset of the stored ones)."""

Progress = Callable[[str, int, int], None]
"""progress(morphology id, PSO iterations done, PSO iterations in all) after every iteration."""


@dataclass(frozen=True)
class Candidate:
    """One graph of the pool with its optimised design."""

    morphology: Morphology
    design: np.ndarray
    score: float
    uncertainty: float
    """Twin gap: mean over the states of max_k Q_k - min_k Q_k."""
    support: dict[str, Any]
    """data_support() of the design."""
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
            "experience": {"episodes": self.support["episodes"], "designs": self.support["designs"]},
            "nearest_stored": self.support["nearest"],
        }


@dataclass(frozen=True)
class Proposal:
    """The ranked candidates (best first), the selected rank, the model that scored them and
    the objective's in-sample calibration."""

    family: str
    model_id: str | None
    ranking: list[Candidate]
    selected: int
    proposal_set: str | None = None
    calibration: Calibration | None = None

    def rows(self, top: int | None = None) -> list[dict[str, Any]]:
        """JSON rows of the best `top` candidates (all by default), best first; the selected one
        is marked (and always included), and so is each candidate whose score is within the twin
        gap of the next one's (`within_twin_gap`, see twin_gap_ties)."""
        keep = self.ranking if top is None else self.ranking[: max(top, 0)]
        ranks = list(range(1, len(keep) + 1))
        if self.selected not in ranks:
            ranks.append(self.selected)
        margins, ties = twin_gap_ties(self.ranking)
        return [
            {**self.ranking[r - 1].row(r), "model": self.model_id, "selected": r == self.selected,
             "margin_to_next": margins[r - 1], "within_twin_gap": ties[r - 1]} for r in ranks
        ]

    def shortfall(self, top: int, graphs_given: bool = False) -> str | None:
        """One line when fewer than `top` candidates could be ranked (one per graph with stored
        episodes, or per graph named in --graphs); None otherwise."""
        n = len(self.ranking)
        if n >= top:
            return None
        which = "were named in --graphs" if graphs_given else f"of {self.family} have stored episodes"
        return (f"{n} candidate{'s' if n != 1 else ''}, not --top {top}: one per graph, and only {n} "
                f"graph{'s' if n != 1 else ''} {which}")


def twin_gap_ties(ranking: Sequence[Candidate]) -> tuple[list[float | None], list[bool]]:
    """Per ranked candidate: its score minus the next one's (None for the last), and whether
    that margin is smaller than the twin gap of either of the two. The twin gap is how much
    the generalist's two Q heads disagree; a smaller margin means their order is not resolved."""
    margins: list[float | None] = []
    ties = []
    for this, after in zip(ranking, list(ranking[1:]) + [None]):
        if after is None:
            margins.append(None)
            ties.append(False)
            continue
        margin = float(this.score - after.score)
        margins.append(margin)
        ties.append(margin < max(this.uncertainty, after.uncertainty))
    return margins, ties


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
    fam = find_family(family, store)
    family = fam.name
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


def objective_states(
    store: Any, morphology: Morphology, limit: int, seed: int, kind: str = DEFAULT_OBJECTIVE_STATES,
    design_ids: Sequence[str] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """At most `limit` stored states of the graph (a seeded random subset) to average o(ξ, G)
    over: (obs_global [S, 5], obs_nodes [S, N, 2]); `kind` is one of OBJECTIVE_STATES. Only
    episodes of the designs `design_ids` count, if given."""
    if kind not in OBJECTIVE_STATES:
        raise AdvisorError(f"objective states must be one of {', '.join(OBJECTIVE_STATES)}, not {kind!r}")
    rng = np.random.default_rng(seed)
    parts = []
    if kind in ("start", "both"):
        try:
            parts.append(store.start_states(morphology.family, morphology.id, design_ids=design_ids))
        except StoreError as exc:
            raise AdvisorError(f"no start states for {morphology.family}/{morphology.id}: {exc}") from None
    if kind in ("trajectory", "both"):
        t = store.load_transitions(morphology.family, morphology.id, design_ids=design_ids)
        if len(t) == 0:
            raise AdvisorError(f"no stored states of {morphology.family}/{morphology.id}")
        parts.append((t.obs_global, t.obs_nodes))
    quota = [limit // len(parts) + (k < limit % len(parts)) for k in range(len(parts))]
    chosen = [_subset(g, n, q, rng) for (g, n), q in zip(parts, quota)]
    return torch.cat([g for g, _ in chosen]), torch.cat([n for _, n in chosen])


def _subset(obs_global: torch.Tensor, obs_nodes: torch.Tensor, limit: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """At most `limit` rows, a random subset in stored order."""
    if obs_global.shape[0] <= limit:
        return obs_global, obs_nodes
    keep = torch.from_numpy(np.sort(rng.choice(obs_global.shape[0], limit, replace=False)))
    return obs_global[keep], obs_nodes[keep]


def pool_objectives(
    generalist: GeneralistNets,
    store: Any,
    pool: Sequence[Morphology],
    start_states: int = DEFAULT_START_STATES,
    seed: int = 0,
    states: str = DEFAULT_OBJECTIVE_STATES,
    device: torch.device = CPU,
) -> list[Objective]:
    """The float32 objective o(ξ, G) of every graph of the pool, over its stored states
    (objective_states; graph k's drawn with seed + k), on `device` (the generalist's)."""
    objectives = []
    for k, m in enumerate(pool):
        start_global, start_nodes = objective_states(store, m, start_states, seed + k, states)
        objectives.append(Objective(generalist, m, to_device(start_global, device), to_device(start_nodes, device)))
    return objectives


def data_support(store: Any, morphology: Morphology, design: np.ndarray) -> dict[str, Any]:
    """How much stored experience backs a design: episodes and designs of its graph, and the
    nearest stored design of the graph (distance: RMS over parameters in [-1, 1] units)."""
    stored = store.designs(morphology.family, morphology.id)
    support: dict[str, Any] = {"episodes": sum(int(r["episodes"]) for r in stored), "designs": len(stored),
                               "nearest": None}
    if stored:
        space = morphology.design_space
        unit = space.normalise(np.array([r["design"] for r in stored], dtype=np.float64))
        distance = np.sqrt(np.mean((unit - space.normalise(np.asarray(design, dtype=np.float64))) ** 2, axis=-1))
        k = int(np.argmin(distance))
        support["nearest"] = {"design_id": stored[k]["design_id"], "distance": float(distance[k]),
                              "episodes": int(stored[k]["episodes"])}
    return support


def optimise_pool(
    objectives: Sequence[Objective],
    store: Any,
    fixes: dict[str, float] | None = None,
    particles: int = 80,
    pso_iters: int = 50,
    seed: int = 0,
    precision: str | None = None,
    progress: Progress | None = None,
) -> list[Candidate]:
    """PSO per graph of the objectives' graphs (search in `precision` as search_precision()
    resolves it on the objectives' device); the candidates, scored in float32, ranked best first."""
    pool = [o.morphology for o in objectives]
    candidates = []
    for k, (objective, pinned) in enumerate(zip(objectives, pinned_spaces(pool, fixes or {}))):
        morphology = objective.morphology

        def tick(i: int, best: float, mid: str = morphology.id) -> None:
            if progress is not None:
                progress(mid, i + 1, pso_iters)

        searched = objective.with_precision(search_precision(precision, objective.device))
        search = optimise_design(searched, pinned, particles, pso_iters, seed + k, tick)
        values = objective.evaluate(search.design[None])
        candidates.append(Candidate(morphology, search.design, float(values.score[0]), float(values.uncertainty[0]),
                                    data_support(store, morphology, search.design), search))
    return [candidates[i] for i in rank_order([c.score for c in candidates])]


def _generalist_for(store: Any, family: str | None, model_id: str | None, graphs: Sequence[str] | None,
                    device: torch.device = CPU) -> tuple[dict[str, Any], list[Morphology], GeneralistNets]:
    """The generalist's models row, the candidate pool and the generalist, loaded onto `device`."""
    if family is not None:
        family = find_family(family, store).name  # an unknown family is named as such, not as one without a generalist
    model = find_generalist(store, family, model_id)
    pool = candidate_pool(store, family or str(model["family"]), graphs)
    generalist, _ = load_generalist(model_folder(store, model), morphology=pool[0], device=device)
    return model, pool, generalist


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
    states: str = DEFAULT_OBJECTIVE_STATES,
    min_episodes: int = DEFAULT_MIN_EPISODES,
    device: torch.device = CPU,
) -> Proposal:
    """Rank the candidate graphs of a family by their PSO-optimised objective and select one.

    The generalist is the latest registered for the family (or `model_id`); with record=True
    the rows of the best `top` candidates are appended to the store's `proposals`. The
    proposal carries the objective's in-sample calibration over the stored designs of the
    pool with at least `min_episodes` episodes. The networks run on `device`.
    """
    if top < 1:
        raise AdvisorError("--top must be at least 1")
    if particles < 1 or pso_iters < 1 or start_states < 1 or min_episodes < 1:
        raise AdvisorError("--particles, --pso-iters, --start-states and --min-episodes must be at least 1")
    model, pool, generalist = _generalist_for(store, family, model_id, graphs, device)
    family = pool[0].family
    objectives = pool_objectives(generalist, store, pool, start_states, seed, states, device)
    ranking = optimise_pool(objectives, store, fixes, particles, pso_iters, seed, precision, progress)
    by_graph = {o.morphology.id: o for o in objectives}
    calibration = calibrate(store, pool, lambda m, designs: by_graph[m.id](designs), min_episodes)
    selected = select_rank(len(ranking), select, np.random.default_rng(seed))
    proposal = Proposal(family, str(model["model_id"]), ranking, selected, calibration=calibration)
    if not record:
        return proposal
    snapshot = store.snapshot()
    rows = []
    for row in proposal.rows(top):
        row["family"], row["model_id"] = row.pop("env"), row.pop("model")
        rows.append({**row, "snapshot": snapshot, "selection": select, "precision": search_precision(precision, device)})
    return Proposal(family, proposal.model_id, ranking, selected, store.append_proposals(rows), calibration)


def score_designs(
    store: Any,
    family: str,
    morphology_id: str,
    designs: Sequence[np.ndarray],
    model_id: str | None = None,
    start_states: int = DEFAULT_START_STATES,
    seed: int = 0,
    states: str = DEFAULT_OBJECTIVE_STATES,
    device: torch.device = CPU,
) -> list[dict[str, Any]]:
    """`score`: the objective, twin gap and data support of given designs of one graph, with the
    objective propose ranks with (no search), on `device`. Rows in the order of the designs."""
    if not designs:
        raise AdvisorError("give at least one design to score")
    if start_states < 1:
        raise AdvisorError("--start-states must be at least 1")
    model, (morphology,), generalist = _generalist_for(store, family, model_id, [morphology_id], device)
    checked = np.array([morphology.validate_design(d) for d in designs])
    (objective,) = pool_objectives(generalist, store, [morphology], start_states, seed, states, device)
    values = objective.evaluate(checked)
    return [
        {"env": morphology.family, "morphology": morphology.id, "dof": morphology.dof, "design": [float(v) for v in d],
         "params": morphology.design_space.as_dict(d), "score": float(score), "uncertainty": float(gap),
         "support": data_support(store, morphology, d), "model": str(model["model_id"]), "states": states}
        for d, score, gap in zip(checked, values.score, values.uncertainty)
    ]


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
    states: str = DEFAULT_OBJECTIVE_STATES,
    device: torch.device = CPU,
) -> tuple[Path, Landscape]:
    """`landscape`: the objective of one graph over its design space (2 parameters: their own
    values as axes) or over the PCA plane of its stored designs and the particles of a PSO run,
    written as a PNG (paper, Appendix "Visualizing the Performance of the Design Space");
    the path and the map. The networks run on `device`."""
    from sgmorph.outputs import png_path
    from sgmorph.report.landscape import design_landscape, plot_landscape

    out = png_path(out)  # a bad file name fails before the search
    model, (morphology,), generalist = _generalist_for(store, family, model_id, [morphology_id], device)
    objectives = pool_objectives(generalist, store, [morphology], start_states, seed, states, device)
    (best,) = optimise_pool(objectives, store, None, particles, pso_iters, seed, precision, progress)
    stored = np.array([r["design"] for r in store.designs(morphology.family, morphology_id)], dtype=np.float64)
    land = design_landscape(
        objectives[0].with_precision(search_precision(precision, device)),
        morphology.design_space,
        {"PSO particles": best.search.evaluated, "stored designs": stored},
        best.design,
        f"{morphology.family}/{morphology_id}: predicted performance o(ξ, G)\nmodel {model['model_id']}",
        resolution,
    )
    return plot_landscape(land, out), land
