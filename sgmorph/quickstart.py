"""The advisor quickstart (README's main job): from nothing to `propose --top 5` in minutes.

On the embedded default (a built-in family, no data to download) it builds a small store
with `collect` (random actions, 2 designs per graph), trains a generalist on it and ranks
the candidate designs. Every step goes through the store, so running it again reuses the
episodes and the generalist already there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from sgmorph.config import LearningConfig, setting
from sgmorph.morphology import design_id, load_family

if TYPE_CHECKING:
    import numpy as np

    from sgmorph.design.records import Proposal
    from sgmorph.store import Store


@dataclass(frozen=True)
class QuickstartPlan:
    """The sizes of the quickstart (small on purpose: it must finish in about 5 minutes); the
    learning settings are the config's but for graph_sac.iterations."""

    family: str = setting("halfcheetah", "Built-in or user family.")
    designs_per_graph: int = setting(2, "Random designs per graph.")
    episodes_per_design: int = setting(2, "Random-action episodes per design.")
    iterations: int = setting(400, "Graph-SAC updates of the generalist (graph_sac.iterations).")
    top: int = setting(5, "Candidates to show.")
    particles: int = setting(40, "PSO particles per graph.")
    pso_iters: int = setting(20, "PSO iterations per graph.")
    seed: int = setting(0, "Seed of the designs, the episodes and the weights.")


Step = Callable[[str, dict[str, Any]], None]
"""step(stage, event): stage is 'collect', 'train' or 'propose'."""


def initial_designs(plan: QuickstartPlan) -> list[tuple[Any, np.ndarray]]:
    """The (morphology, design) pairs of the initial pool: seeded random designs per graph."""
    import numpy as np  # here, not at the top: the CLI reads QuickstartPlan for its options

    rng = np.random.default_rng(plan.seed)
    return [
        (m, m.design_space.sample(seed=rng))
        for m in load_family(plan.family).morphologies
        for _ in range(plan.designs_per_graph)
    ]


def run_quickstart(store: Store, plan: QuickstartPlan = QuickstartPlan(), step: Step | None = None) -> Proposal:
    """Collect the initial pool (skipping designs already stored), train, propose."""
    from sgmorph.collect import RandomPolicy, collect
    from sgmorph.design.advisor import SearchSettings, propose
    from sgmorph.rl.training import train_generalist

    notify = step or (lambda stage, event: None)
    pool = initial_designs(plan)
    stored = {(r["morphology"], r["design_id"]) for r in store.summary() if r["family"] == plan.family}
    for k, (m, design) in enumerate(pool):
        if (m.id, design_id(design)) in stored:
            notify("collect", {"design": k + 1, "designs": len(pool), "skipped": True, "morphology": m.id})
            continue
        result = collect(store, m, design, plan.episodes_per_design, RandomPolicy(m.dof, plan.seed + k), seed=plan.seed + 100 * k)
        notify("collect", {"design": k + 1, "designs": len(pool), "morphology": m.id, "return": result["mean_return"]})
    train_generalist(
        store,
        plan.family,
        LearningConfig(),
        iterations=plan.iterations,
        seed=plan.seed,
        progress=lambda it, metrics: notify("train", {"iteration": it, "iterations": plan.iterations, **metrics}),
    )
    return propose(
        store,
        plan.family,
        top=plan.top,
        settings=SearchSettings(particles=plan.particles, pso_iters=plan.pso_iters, seed=plan.seed),
        progress=lambda morphology, done, total: notify("propose", {"morphology": morphology, "done": done, "total": total}),
    )
