"""`propose`: optimise a design for every candidate graph, rank them, select the next robot
(paper, section "Morphology Optimization" and Algorithm 1, line "Find design parameters").

    proposal = propose(store, "halfcheetah", top=3)      # latest generalist of the family
    proposal.rows()                                      # the rows of `propose --json`, best first

For each graph G of the pool: the states the objective averages over, from the stored
training episodes of G (a seeded random subset; `SearchSettings.states` says which: step-0
states, states along stored trajectories, or both), PSO of the advisor's score over the
free design parameters, then the best design's score and twin gap. The score is o(ξ, G) of
Eq. mopt made conservative (sgmorph.design.objective.conservative_score), and the search
stays within a trust region around the stored designs of the graph (`trust_penalty`): a
learned critic is trusted near its data, not in the corners it extrapolates to. The
triples (G, ξ, score) are ranked best first and one is selected, greedily or by rank. The
ranking comes with its in-sample calibration (sgmorph.design.calibration), the latest
`verify` result of the generalist, and an estimate of how converged its critic is
(sgmorph.design.trust). `score` scores given designs the same way, without a search.
`SearchSettings.advisor` other than q hands the ranking to an advisor that learns from the
store's evaluated designs (sgmorph.design.learned, sgmorph.design.gp).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import torch

from sgmorph.config import (
    ADVISORS, DEFAULT_ADVISOR, DEFAULT_BOUNDARY, DEFAULT_GAP_PENALTY, DEFAULT_MIN_EVALUATIONS, DEFAULT_OBJECTIVE_STATES,
    DEFAULT_PARTICLES, DEFAULT_PSO_ITERS, DEFAULT_START_STATES, DEFAULT_TRAINING_LABELS, DEFAULT_TRUST_RADIUS,
    DEFAULT_TWIN, OBJECTIVE_STATES, PSO_BOUNDARIES, TWIN_REDUCTIONS,
)
from sgmorph.design.calibration import Calibration, calibrate
from sgmorph.design.generalist import find_generalist
from sgmorph.design.objective import GeneralistNets, Objective, search_precision
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOResult, PSOSettings, optimise_design
from sgmorph.design.selection import SelectMode, rank_order, select_rank
from sgmorph.design.trust import FAR_FROM_DATA, Convergence, convergence_of
from sgmorph.design.verify import latest_verify
from sgmorph.errors import AdvisorError, StoreError
from sgmorph.morphology import DesignSpace, Morphology, find_family
from sgmorph.nn.device import CPU, to_device
from sgmorph.rl.models import load_generalist, model_folder
from sgmorph.store import Store

if TYPE_CHECKING:
    from sgmorph.design.learned import Advice
    from sgmorph.report.landscape import Landscape

Progress = Callable[[str, int, int], None]
"""progress(morphology id, PSO iterations done, PSO iterations in all) after every iteration."""

TRUST_PENALTY = 100.0
"""Score lost per unit of distance beyond the trust radius: far more than scores differ within
a graph, so the search keeps inside the region unless no stored design is near."""


@dataclass(frozen=True)
class SearchSettings:
    """How the advisor scores and searches designs (propose, score, landscape, coadapt)."""

    particles: int = DEFAULT_PARTICLES
    pso_iters: int = DEFAULT_PSO_ITERS
    start_states: int = DEFAULT_START_STATES
    """States per graph in the objective (a seeded random subset of the stored ones)."""
    states: str = DEFAULT_OBJECTIVE_STATES
    twin: str = DEFAULT_TWIN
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
    """Who ranks the pool: q (this module's search), gp, hybrid or auto (sgmorph.design.learned)."""
    training_labels: bool = DEFAULT_TRAINING_LABELS
    """gp, hybrid, auto: label designs without evaluation episodes by their training episodes."""

    def __post_init__(self) -> None:
        if min(self.particles, self.pso_iters, self.start_states, self.min_episodes) < 1:
            raise AdvisorError("--particles, --pso-iters, --start-states and --min-episodes must be at least 1")
        for value, allowed, option in ((self.states, OBJECTIVE_STATES, "--states"), (self.twin, TWIN_REDUCTIONS, "--twin"),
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
        return {"states": self.states, "start_states": self.start_states, "twin": self.twin,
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
                   gap_penalty=float(r.get("gap_penalty", DEFAULT_GAP_PENALTY)), seed=int(r.get("seed", 0)))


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
        """The JSON row of `propose --json`, without the model and the calibration."""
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
            "far_from_data": far_from_data(self.support),
        }


def far_from_data(support: dict[str, Any]) -> bool:
    """Whether a design is farther than FAR_FROM_DATA from every stored design of its graph."""
    nearest = support.get("nearest")
    return nearest is None or nearest["distance"] > FAR_FROM_DATA


@dataclass(frozen=True)
class GeneralistInfo:
    """The generalist that scored: its id, whether its training was interrupted, its convergence."""

    model_id: str
    interrupted: bool
    convergence: Convergence

    def warnings(self, family: str) -> list[str]:
        """Plain lines on what limits this generalist's advice (empty when nothing does)."""
        lines = []
        if self.interrupted:
            lines.append(f"the generalist {self.model_id} was interrupted before its planned updates "
                         f"(`sgmorph train-generalist --env {family} --resume` continues it)")
        advice = self.convergence.advice(family)
        if advice is not None:
            lines.append(advice)
        return lines

    def to_json(self) -> dict[str, Any]:
        return {"model_id": self.model_id, "interrupted": self.interrupted, "convergence": self.convergence.to_json()}


@dataclass(frozen=True)
class Proposal:
    """The ranked candidates (best first), the selected rank, the generalist that scored them and
    the objective's in-sample calibration."""

    family: str
    generalist: GeneralistInfo
    ranking: list[Candidate]
    selected: int
    settings: SearchSettings = field(default_factory=SearchSettings)
    proposal_set: str | None = None
    calibration: Calibration | None = None
    advice: Advice | None = None
    """Which advisor ranked and the data each graph had (sgmorph.design.learned)."""

    @property
    def model_id(self) -> str:
        return self.generalist.model_id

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

    def record_rows(self, top: int | None = None, **extra: Any) -> list[dict[str, Any]]:
        """The rows of the store's `proposals` table for the best `top` candidates (all by
        default): the JSON rows with family and model_id named as the table names them, plus
        the search settings and `extra`."""
        out = []
        for row in self.rows(top):
            row["family"], row["model_id"] = row.pop("env"), row.pop("model")
            out.append({**row, "search": self.settings.to_json(), **extra})
        return out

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


def score_ties(scores: Sequence[float], gaps: Sequence[float]) -> list[bool]:
    """Per design: whether its score is within the twin gap (its own or the other's) of another
    design's score, so that the generalist does not resolve their order (`score`, `landscape`)."""
    s, g = np.asarray(scores, dtype=np.float64), np.asarray(gaps, dtype=np.float64)
    close = np.abs(s[:, None] - s[None, :]) < np.maximum(g[:, None], g[None, :])
    np.fill_diagonal(close, False)
    return [bool(v) for v in close.any(axis=1)]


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


def candidate_pool(store: Store, family: str, graphs: Sequence[str] | None) -> list[Morphology]:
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
    store: Store, morphology: Morphology, limit: int, seed: int, kind: str = DEFAULT_OBJECTIVE_STATES,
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
    store: Store,
    pool: Sequence[Morphology],
    settings: SearchSettings = SearchSettings(),
    device: torch.device = CPU,
) -> list[Objective]:
    """The float32 advisor score of every graph of the pool, over its stored states
    (objective_states; graph k's drawn with seed + k), on `device` (the generalist's)."""
    objectives = []
    for k, m in enumerate(pool):
        start_global, start_nodes = objective_states(store, m, settings.start_states, settings.seed + k, settings.states)
        objectives.append(Objective(generalist, m, to_device(start_global, device), to_device(start_nodes, device),
                                    twin=settings.twin, gap_penalty=settings.gap_penalty))
    return objectives


def nearest_distance(space: DesignSpace, designs: np.ndarray, stored: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For designs [P, dim] (raw values): the distance to the nearest of the stored designs
    [M, dim] and its index, the distance the RMS over parameters in normalised [-1, 1] units."""
    unit = space.normalise(np.asarray(designs, dtype=np.float64).reshape(-1, space.dim))
    known = space.normalise(np.asarray(stored, dtype=np.float64).reshape(-1, space.dim))
    distance = np.sqrt(np.mean((unit[:, None, :] - known[None, :, :]) ** 2, axis=-1))
    return distance.min(axis=1), distance.argmin(axis=1)


def trust_penalty(distance: np.ndarray, radius: float) -> np.ndarray:
    """What the search subtracts from a design's score for leaving the trust region: TRUST_PENALTY
    per unit of distance beyond `radius` to the nearest stored design (0 inside)."""
    return TRUST_PENALTY * np.maximum(0.0, np.asarray(distance) - radius)


def data_support(store: Store, morphology: Morphology, design: np.ndarray) -> dict[str, Any]:
    """How much stored experience backs a design: episodes and designs of its graph, and the
    nearest stored design of the graph (distance: RMS over parameters in [-1, 1] units)."""
    stored = store.designs(morphology.family, morphology.id)
    support: dict[str, Any] = {"episodes": sum(int(r["episodes"]) for r in stored), "designs": len(stored),
                               "nearest": None}
    if stored:
        distance, k = nearest_distance(morphology.design_space, np.asarray(design)[None],
                                       np.array([r["design"] for r in stored]))
        support["nearest"] = {"design_id": stored[int(k[0])]["design_id"], "distance": float(distance[0]),
                              "episodes": int(stored[int(k[0])]["episodes"])}
    return support


def within_trust_region(objective: Objective, stored: np.ndarray, radius: float) -> Callable[[np.ndarray], np.ndarray]:
    """The score the search maximises in a trust region: the objective less trust_penalty of
    each design's distance to the nearest stored design."""
    def score(designs: np.ndarray) -> np.ndarray:
        distance, _ = nearest_distance(objective.space, designs, stored)
        return objective(designs) - trust_penalty(distance, radius)

    return score


def swarm_start(pinned: PinnedSpace, stored: np.ndarray, particles: int, radius: float, seed: int) -> np.ndarray | None:
    """The initial swarm of a trust-region search: the stored designs' free parameters (in
    turn) plus uniform noise of up to `radius`, so that the search starts inside the region."""
    if len(stored) == 0 or pinned.num_free == 0:
        return None
    rng = np.random.default_rng(seed)
    centres = pinned.unit(stored)[np.arange(particles) % len(stored)]
    return np.clip(centres + rng.uniform(-radius, radius, centres.shape), -1.0, 1.0)


def optimise_pool(
    objectives: Sequence[Objective],
    store: Store,
    fixes: dict[str, float] | None = None,
    settings: SearchSettings = SearchSettings(),
    progress: Progress | None = None,
) -> list[Candidate]:
    """PSO per graph of the objectives' graphs (search in `settings.precision` as search_precision()
    resolves it on the objectives' device), within the trust region if one is set; the
    candidates, scored in float32, ranked best first."""
    pool = [o.morphology for o in objectives]
    s = settings
    candidates = []
    for k, (objective, pinned) in enumerate(zip(objectives, pinned_spaces(pool, fixes or {}))):
        morphology = objective.morphology

        def tick(i: int, best: float, mid: str = morphology.id) -> None:
            if progress is not None:
                progress(mid, i + 1, s.pso_iters)

        searched = objective.with_precision(search_precision(s.precision, objective.device))
        stored = np.array([r["design"] for r in store.designs(morphology.family, morphology.id)], dtype=np.float64)
        trusted = s.trust_region and len(stored) > 0
        score = within_trust_region(searched, stored, s.trust_radius) if trusted else searched
        start = swarm_start(pinned, stored, s.particles, s.trust_radius, s.seed + k) if trusted else None
        search = optimise_design(score, pinned, s.pso(k), tick, start)
        values = objective.evaluate(search.design[None])
        candidates.append(Candidate(morphology, search.design, float(values.score[0]), float(values.uncertainty[0]),
                                    data_support(store, morphology, search.design), search))
    return [candidates[i] for i in rank_order([c.score for c in candidates])]


def _generalist_for(store: Store, family: str | None, model_id: str | None, graphs: Sequence[str] | None,
                    device: torch.device = CPU) -> tuple[GeneralistInfo, list[Morphology], GeneralistNets]:
    """The generalist's description, the candidate pool and the generalist, loaded onto `device`."""
    if family is not None:
        family = find_family(family, store).name  # an unknown family is named as such, not as one without a generalist
    model = find_generalist(store, family, model_id)
    pool = candidate_pool(store, family or str(model["family"]), graphs)
    generalist, meta = load_generalist(model_folder(store, model), morphology=pool[0], device=device)
    info = GeneralistInfo(str(model["model_id"]), bool(meta.get("interrupted")), convergence_of(meta))
    return info, pool, generalist


def propose(
    store: Store,
    family: str | None = None,
    top: int = 1,
    select: SelectMode = "greedy",
    fixes: dict[str, float] | None = None,
    graphs: Sequence[str] | None = None,
    model_id: str | None = None,
    settings: SearchSettings = SearchSettings(),
    record: bool = True,
    progress: Progress | None = None,
    device: torch.device = CPU,
) -> Proposal:
    """Rank the candidate graphs of a family by their PSO-optimised score (or by the learned
    advisor `settings.advisor` names: sgmorph.design.learned) and select one.

    The generalist is the latest registered for the family (or `model_id`); with record=True
    the rows of the best `top` candidates are appended to the store's `proposals`. The
    proposal carries the in-sample calibration over the evaluated stored designs of the pool
    and the generalist's latest `verify` result. The networks run on `device`.
    """
    if top < 1:
        raise AdvisorError("--top must be at least 1")
    info, pool, generalist = _generalist_for(store, family, model_id, graphs, device)
    family = pool[0].family
    objectives = pool_objectives(generalist, store, pool, settings, device)
    from sgmorph.design.learned import rank_with  # it builds on this module's search

    ranking, advice = rank_with(settings.advisor, objectives, store, fixes, settings, progress)
    by_graph = {o.morphology.id: o for o in objectives}
    calibration = calibrate(store, pool, lambda m, designs: by_graph[m.id](designs), settings.min_episodes,
                            latest_verify(store, info.model_id))
    selected = select_rank(len(ranking), select, np.random.default_rng(settings.seed))
    proposal = Proposal(family, info, ranking, selected, settings, calibration=calibration, advice=advice)
    if not record:
        return proposal
    rows = proposal.record_rows(top, snapshot=store.snapshot(), selection=select,
                                precision=search_precision(settings.precision, device))
    return Proposal(family, info, ranking, selected, settings, store.append_proposals(rows), calibration, advice)


def score_designs(
    store: Store,
    family: str,
    morphology_id: str,
    designs: Sequence[np.ndarray],
    model_id: str | None = None,
    settings: SearchSettings = SearchSettings(),
    device: torch.device = CPU,
) -> list[dict[str, Any]]:
    """`score`: the advisor's score, twin gap and data support of given designs of one graph, as
    propose scores (no search), on `device`. Rows in the order of the designs; `within_twin_gap`
    marks a design whose score is within the twin gap of another's (score_ties)."""
    if not designs:
        raise AdvisorError("give at least one design to score")
    info, (morphology,), generalist = _generalist_for(store, family, model_id, [morphology_id], device)
    checked = np.array([morphology.validate_design(d) for d in designs])
    (objective,) = pool_objectives(generalist, store, [morphology], settings, device)
    values = objective.evaluate(checked)
    ties = score_ties(values.score, values.uncertainty)
    rows = []
    for d, score, gap, tie in zip(checked, values.score, values.uncertainty, ties):
        support = data_support(store, morphology, d)
        rows.append({"env": morphology.family, "morphology": morphology.id, "dof": morphology.dof,
                     "design": [float(v) for v in d], "params": morphology.design_space.as_dict(d),
                     "score": float(score), "uncertainty": float(gap), "within_twin_gap": tie,
                     "support": support, "far_from_data": far_from_data(support), "model": info.model_id,
                     "states": settings.states, "generalist": info.to_json()})
    return rows


def map_design_space(
    store: Store,
    family: str,
    morphology_id: str,
    out: str | Path,
    model_id: str | None = None,
    settings: SearchSettings = SearchSettings(pso_iters=10),
    resolution: int = 60,
    progress: Progress | None = None,
    device: torch.device = CPU,
) -> tuple[Path, Landscape]:
    """`landscape`: the advisor's score of one graph over its design space (2 parameters: their own
    values as axes) or over the PCA plane of its stored designs and the particles of a PSO run,
    written as a PNG (paper, Appendix "Visualizing the Performance of the Design Space");
    the path and the map. The networks run on `device`."""
    from sgmorph.outputs import png_path
    from sgmorph.report.landscape import design_landscape, plot_landscape

    out = png_path(out)  # a bad file name fails before the search
    info, (morphology,), generalist = _generalist_for(store, family, model_id, [morphology_id], device)
    objectives = pool_objectives(generalist, store, [morphology], settings, device)
    (best,) = optimise_pool(objectives, store, None, settings, progress)
    stored = np.array([r["design"] for r in store.designs(morphology.family, morphology.id)], dtype=np.float64)
    land = design_landscape(
        objectives[0].with_precision(search_precision(settings.precision, device)),
        morphology.design_space,
        {"PSO particles": best.search.evaluated, "stored designs": stored},
        best.design,
        f"{morphology.family}/{morphology_id}: predicted performance o(ξ, G)\nmodel {info.model_id}",
        resolution,
    )
    land = dataclasses.replace(land, tie_level=best.score - best.uncertainty)
    return plot_landscape(land, out), land
