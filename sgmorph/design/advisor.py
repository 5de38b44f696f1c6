"""`propose`: optimise a design for every candidate graph, rank them, select the next robot
(paper, section "Morphology Optimization" and Algorithm 1, line "Find design parameters").

    proposal = propose(store, "halfcheetah", top=3)      # latest generalist of the family
    proposal.rows()                                      # the rows of `propose --json`, best first

It reads as the paper's steps: the pool of candidate graphs (`candidate_pool`), an objective
per graph (`pool_objectives`: o(ξ, G) of Eq. mopt made conservative,
sgmorph.design.objective.conservative_score, averaged over a seeded random subset of the
graph's stored states; `SearchSettings.states` says which: step-0 states, states along stored
trajectories, or both), the search (`optimise_pool`: PSO over the free design parameters,
within the trust region of sgmorph.design.region around the stored designs of the graph),
then the rows (sgmorph.design.records): the triples (G, ξ, score) ranked best first and one
selected, greedily or by rank. The ranking comes with its in-sample calibration
(sgmorph.design.calibration), the latest `verify` of the same generalist and search settings
(sgmorph.design.checks), and an estimate of how converged its critic is (sgmorph.design.trust).
`score` scores given designs the same way, without a search. `SearchSettings.advisor` other
than q hands the ranking to an advisor that learns from the store's evaluated designs
(sgmorph.design.learned, sgmorph.design.gp).
"""

from __future__ import annotations

import dataclasses
import math
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
import torch

from sgmorph.config import DEFAULT_OBJECTIVE_STATES, OBJECTIVE_STATES
from sgmorph.design.calibration import calibrate
from sgmorph.design.checks import latest_verify
from sgmorph.design.generalist import find_generalist
from sgmorph.design.objective import GeneralistNets, Objective, scoring_nets, search_precision
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import optimise_design
from sgmorph.design.records import Candidate, GeneralistInfo, Proposal, score_ties
from sgmorph.design.region import data_support, far_from_data, penalty_scale, swarm_start, within_trust_region
from sgmorph.design.selection import SelectMode, rank_order, select_rank
from sgmorph.design.settings import SearchSettings
from sgmorph.design.trust import convergence_of
from sgmorph.errors import AdvisorError, StoreError
from sgmorph.morphology import Morphology, find_family
from sgmorph.nn.device import CPU, to_device
from sgmorph.rl.models import load_generalist, model_folder
from sgmorph.store import Store

if TYPE_CHECKING:
    from sgmorph.report.landscape import Landscape

Progress = Callable[[str, int, int], None]
"""progress(morphology id, PSO iterations done, PSO iterations in all) after every iteration."""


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
    design_ids: Sequence[str] | None = None, until: datetime | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """At most `limit` stored states of the graph (a seeded random subset) to average o(ξ, G)
    over: (obs_global [S, 5], obs_nodes [S, N, 2]); `kind` is one of OBJECTIVE_STATES. Only
    episodes of the designs `design_ids` count, if given, and only episodes stored before
    `until` (the states a recorded proposal set was scored on)."""
    if kind not in OBJECTIVE_STATES:
        raise AdvisorError(f"objective states must be one of {', '.join(OBJECTIVE_STATES)}, not {kind!r}")
    rng = np.random.default_rng(seed)
    parts = []
    if kind in ("start", "both"):
        try:
            parts.append(store.start_states(morphology.family, morphology.id, design_ids=design_ids, until=until))
        except StoreError as exc:
            raise AdvisorError(f"no start states for {morphology.family}/{morphology.id}: {exc}") from None
    if kind in ("trajectory", "both"):
        t = store.load_transitions(morphology.family, morphology.id, design_ids=design_ids, until=until)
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
    states_seed: int | None = None,
    until: datetime | None = None,
) -> list[Objective]:
    """The float32 advisor score of every graph of the pool, over its stored states
    (objective_states; graph k's drawn with seed + k, or with states_seed + k, from the
    episodes stored before `until` if given), on `device` (the generalist's)."""
    objectives = []
    first = settings.seed if states_seed is None else states_seed
    for k, m in enumerate(pool):
        start_global, start_nodes = objective_states(store, m, settings.start_states, first + k, settings.states,
                                                     until=until)
        objectives.append(Objective(scoring_nets(generalist, settings.head), m, to_device(start_global, device), to_device(start_nodes, device),
                                    twin=settings.twin, gap_penalty=settings.gap_penalty))
    return objectives


def optimise_pool(
    objectives: Sequence[Objective],
    store: Store,
    fixes: dict[str, float] | None = None,
    settings: SearchSettings = SearchSettings(),
    progress: Progress | None = None,
) -> list[Candidate]:
    """PSO per graph of the objectives' graphs (search in `settings.precision` as search_precision()
    resolves it on the objectives' device), within the trust region if one is set; the
    candidates, scored in float32, ranked best first. The objectives are pool_objectives' of
    these settings: graph k's states were drawn with seed + k."""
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
        start = swarm_start(pinned, stored, s.particles, s.trust_radius, s.seed + k) if s.trust_region else None
        score = searched
        if start is not None:  # the penalty in standard deviations of the start swarm's scores
            scale = penalty_scale(searched(pinned.designs(start)))
            score = within_trust_region(searched, pinned, stored, s.trust_radius, scale)
        search = optimise_design(score, pinned, s.pso(k), tick, start)
        values = objective.evaluate(search.design[None])
        candidates.append(Candidate(morphology, search.design, float(values.score[0]), float(values.uncertainty[0]),
                                    data_support(store, morphology, search.design), search, s.seed + k))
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
    and the latest `verify` of a proposal set of this generalist and these search settings.
    The networks run on `device`.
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
                            latest_verify(store, info.model_id, settings.to_json()))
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
    states_seed: int | None = None,
    until: datetime | None = None,
) -> list[dict[str, Any]]:
    """`score`: the advisor's score, twin gap and data support of given designs of one graph, as
    propose scores (no search), on `device`. Rows in the order of the designs; `within_twin_gap`
    marks a design whose score is within the twin gap of another's (score_ties). The states are
    drawn with `states_seed` (default settings.seed) from the episodes stored before `until`:
    a recorded proposal's `states_seed` and time score it on the states propose used."""
    if not designs:
        raise AdvisorError("give at least one design to score")
    info, (morphology,), generalist = _generalist_for(store, family, model_id, [morphology_id], device)
    checked = np.array([morphology.validate_design(d) for d in designs])
    (objective,) = pool_objectives(generalist, store, [morphology], settings, device, states_seed, until)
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
