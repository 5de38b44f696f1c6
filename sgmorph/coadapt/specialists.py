"""The specialist of a cycle: distilled from the generalist, fresh, or resumed from the
checkpoint a killed run left (sgmorph.rl.models), then wrapped as the collecting policy."""

from __future__ import annotations

import numpy as np
import torch

from sgmorph.config import LearningConfig
from sgmorph.morphology import Morphology, design_id
from sgmorph.morphology.task import observation_size
from sgmorph.nn.checkpoint import load_meta
from sgmorph.nn.device import CPU
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import load_specialist, model_folder, save_model
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.rl.training import distill_specialist
from sgmorph.store import Store

from sgmorph.coadapt.policies import PriorSpecialistPolicy


def stored_specialist(store: Store, morphology: Morphology, design: np.ndarray, cycle: int,
                      device: torch.device = CPU) -> tuple[Specialist, int] | None:
    """The newest checkpoint of this cycle's specialist (loaded onto `device`) and the episodes
    it was trained on: a mid-cycle checkpoint of the run, else the distilled specialist of this design."""
    did = design_id(design)
    best: tuple[int, object] | None = None
    for row in store.models():
        if row["kind"] != "specialist" or row["design_id"] != did or row["morphology"] != morphology.id:
            continue
        meta = load_meta(model_folder(store, row))
        if meta.get("coadapt_cycle", cycle) != cycle:
            continue
        episodes = int(meta.get("coadapt_episodes", 0))
        if best is None or episodes >= best[0]:
            best = (episodes, row)
    if best is None:
        return None
    specialist, _ = load_specialist(model_folder(store, best[1]), device)
    return specialist, best[0]


def cycle_specialist(store: Store, morphology: Morphology, design: np.ndarray, cycle: int, transfer: bool,
                     config: LearningConfig, seed: int, device: torch.device = CPU) -> tuple[Specialist, int]:
    """Algorithm 1, "Initialize and transfer policy and q-values from generalists networks to
    specialists networks" (transfer=True), or a fresh specialist; a checkpoint left by an
    earlier attempt at this cycle is resumed instead. Returns it, on `device`, and the episodes it has seen."""
    found = stored_specialist(store, morphology, design, cycle, device)
    if found is not None:
        return found
    torch.manual_seed(seed)
    if transfer:
        result = distill_specialist(store, morphology, design, config, seed=seed, device=device)
        row = next(r for r in store.models() if r["model_id"] == result["model_id"])
        specialist, _ = load_specialist(model_folder(store, row), device)
        return specialist, 0
    return Specialist(observation_size(morphology.dof), morphology.dof, config.sac, device), 0


def specialist_collector(store: Store, morphology: Morphology, design: np.ndarray, specialist: Specialist,
                         config: LearningConfig, seed: int, generalist: Generalist | None = None,
                         prior_weight: float = 0.0) -> SpecialistPolicy:
    """The collecting policy (with the GNN prior if prior_weight > 0); its replay starts with the
    stored episodes of this (G, ξ) (none for a new design, all committed ones on resume)."""
    iters = config.sac.train_iters
    if prior_weight > 0 and generalist is not None:
        policy: SpecialistPolicy = PriorSpecialistPolicy(specialist, iters, generalist, morphology, design, prior_weight, seed)
    else:
        policy = SpecialistPolicy(specialist, iters, seed)
    if any(r["design_id"] == design_id(design) for r in store.designs(morphology.family, morphology.id)):
        t = store.load_transitions(morphology.family, morphology.id, design_ids=[design_id(design)])
        policy.add(t.obs_global, t.obs_nodes, t.action, t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated)
    return policy


def save_specialist(store: Store, specialist: Specialist, morphology: Morphology, design: np.ndarray,
                    config: LearningConfig, run_id: str, cycle: int, episodes: int) -> str:
    """Checkpoint a cycle's specialist after `episodes` episodes (for resuming a killed run)."""
    meta = {"family": morphology.family, "morphology": morphology.id, "morphologies": [morphology.id],
            "design": [float(v) for v in design], "design_id": design_id(design),
            "coadapt_run": run_id, "coadapt_cycle": cycle, "coadapt_episodes": episodes}
    return save_model(store, "specialist", specialist, meta, config)
