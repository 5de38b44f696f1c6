"""Training runs over the store: the generalist on every stored morphology of a family,
and the distillation of a specialist for a new (G, ξ). Both save a checkpoint and register it."""

from __future__ import annotations

import random
from typing import Any, Sequence

import numpy as np
import torch

from sgmorph.config import GNN_ARCHITECTURE, ConfigError, GraphSACConfig, LearningConfig
from sgmorph.errors import SgmorphError
from sgmorph.interrupts import Interrupted, explain, stop_requests
from sgmorph.morphology import Family, Morphology, design_id, find_family
from sgmorph.nn.device import CPU, generator_on, to_device
from sgmorph.nn.graph_batch import design_features
from sgmorph.rl.distill import ImaginedStates, ProgressFn, distill, sample_imagined_states
from sgmorph.rl.graph_sac import Generalist
from sgmorph.nn.checkpoint import load_meta
from sgmorph.rl.models import find_model, load_generalist, model_folder, save_model
from sgmorph.rl.replay import Bucket, GraphReplay
from sgmorph.rl.returns import episode_ends, n_step_window, returns_to_go
from sgmorph.rl.updates import to_floats
from sgmorph.store import Store, Transitions
from sgmorph.store.loading import NothingMatches
from sgmorph.store.provenance import DEFAULT_PURPOSE

LOG_EVERY = 100
"""Updates between two reads of the losses from the device (for the progress bar): a read
waits for the device to finish, so the update loop reads them only this often."""


class NoDataError(SgmorphError):
    """The store holds no experience to learn from for the request."""


def design_bucket(morphology: Morphology, design: torch.Tensor, t: Transitions, device: torch.device = CPU,
                  config: GraphSACConfig | None = None) -> Bucket:
    """The transitions `t` (on the host, in stored order) of one design ξ [D] of a graph as its
    (G, ξ) bucket on `device`, copied there once through pinned memory; with n-step targets
    (config.n_step > 1) each row sums the rewards of its window and ends at its last state,
    with the design head (config.mc_head) each row has its return-to-go (sgmorph.rl.returns)."""
    def put(x: torch.Tensor) -> torch.Tensor:
        return to_device(x, device)

    config = config or GraphSACConfig()
    reward, next_global, next_nodes, terminated = t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated
    discount = return_to_go = None
    if config.n_step > 1 or config.mc_head:
        ends = episode_ends(t.terminated, t.truncated)
    if config.n_step > 1:
        reward, last, steps = n_step_window(t.reward, ends, config.gamma, config.n_step)
        next_global, next_nodes, terminated = t.next_obs_global[last], t.next_obs_nodes[last], t.terminated[last]
        discount = put(config.gamma ** steps.float())
    if config.mc_head:
        return_to_go = put(returns_to_go(t.reward, ends, config.gamma))
    return Bucket(
        key=f"{morphology.id}/{design_id(design.double().numpy())}",
        graph=morphology.graph,
        design_features=put(design_features(morphology.design_space, design)),
        obs_global=put(t.obs_global),
        obs_nodes=put(t.obs_nodes),
        action=put(t.action),
        reward=put(reward),
        next_obs_global=put(next_global),
        next_obs_nodes=put(next_nodes),
        terminated=put(terminated.float()),
        discount=discount,
        return_to_go=return_to_go,
    )


def buckets_of(store: Store, morphology: Morphology, device: torch.device = CPU,
               purpose: str | None = DEFAULT_PURPOSE, config: GraphSACConfig | None = None) -> list[Bucket]:
    """All stored transitions of one graph as (G, ξ) buckets on `device`, one per design
    (design_bucket, with `config`'s targets); only those collected for training unless
    `purpose` says otherwise (None: every episode)."""
    try:
        t = store.load_transitions(morphology.family, morphology.id, purpose=purpose)
    except NothingMatches:  # a graph with evaluation episodes only
        return []
    if len(t) == 0:
        return []
    designs, inverse = torch.unique(t.design, dim=0, return_inverse=True)
    return [design_bucket(morphology, d, t.index((inverse == k).nonzero().squeeze(1)), device, config)
            for k, d in enumerate(designs)]


def resolve_family(family: str | Family, store: Store) -> Family:
    """`family` as find_family knows it; a Family already resolved is not looked up again."""
    return family if isinstance(family, Family) else find_family(family, store)


def family_replay(store: Store, family: str | Family, morphology_ids: Sequence[str] | None = None,
                  device: torch.device = CPU, purpose: str | None = DEFAULT_PURPOSE,
                  config: GraphSACConfig | None = None) -> tuple[GraphReplay, list[str]]:
    """The generalist's replay over every stored morphology of `family` (or only those listed), on
    `device`: their training episodes, or those of `purpose` (None: every episode), with
    `config`'s targets (design_bucket)."""
    fam = resolve_family(family, store)
    family = fam.name
    stored = [r["morphology"] for r in store.morphologies(family)]
    chosen = stored if not morphology_ids else [m for m in stored if m in set(morphology_ids)]
    buckets = [b for m in chosen for b in buckets_of(store, fam.morphology(m), device, purpose, config)]
    if not buckets:
        raise NoDataError(
            f"the store {store.root} holds no transitions of family {family!r}"
            + (f" for morphologies {', '.join(morphology_ids)}" if morphology_ids else "")
            + "; run `sgmorph collect` first"
        )
    return GraphReplay(buckets), chosen


def planned_updates(store: Store, family: str, config: LearningConfig, iterations: int | None = None,
                    resume: bool = False) -> int:
    """The updates a train-generalist run makes: `iterations` when given; else, resuming a
    generalist whose run was interrupted, the updates that run had left of its plan; else
    graph_sac.iterations (a resumed finished generalist makes that many more)."""
    if iterations is not None:
        return iterations
    if resume:
        meta = load_meta(model_folder(store, find_model(store, "generalist", family)))
        if meta.get("interrupted") and "iterations_planned" in meta:
            return max(1, int(meta["iterations_planned"]) - int(meta.get("iterations", 0)))
    return config.graph_sac.iterations


def resumed_config(store: Store, family: str) -> LearningConfig:
    """The config of the family's newest generalist: the base of a resumed run's config."""
    return LearningConfig.from_dict(load_meta(model_folder(store, find_model(store, "generalist", family)))["config"])


def check_architecture(parent: GraphSACConfig, wanted: GraphSACConfig) -> None:
    """A resumed generalist keeps the shape of its weights: refuse other GNN_ARCHITECTURE values."""
    changed = [k for k in GNN_ARCHITECTURE if getattr(parent, k) != getattr(wanted, k)]
    if changed:
        raise ConfigError("a resumed generalist keeps its architecture: " + ", ".join(
            f"graph_sac.{k} is {getattr(parent, k)}, not {getattr(wanted, k)}" for k in changed))


def train_generalist(
    store: Store,
    family: str | Family,
    config: LearningConfig | None = None,
    iterations: int | None = None,
    resume: bool = False,
    morphology_ids: Sequence[str] | None = None,
    seed: int | None = None,
    progress: ProgressFn | None = None,
    device: torch.device = CPU,
    include_evaluation: bool = False,
) -> dict[str, Any]:
    """Train (or resume) the family's generalist with Graph-SAC on all its stored training
    experience (and its evaluation episodes too with `include_evaluation`), on
    `device` (a resumed generalist continues there, whichever device trained it before);
    progress(update, losses) follows every update, the losses read every LOG_EVERY updates.

    A resumed run continues the newest generalist; its config defaults to that generalist's
    (build one with load_config(..., base=resumed_config(store, family)) to change settings);
    the architecture cannot change. It makes planned_updates: the updates an interrupted run
    had left, unless `iterations` says otherwise. Returns {"model_id", "family", "iterations", "morphologies",
    "metrics", "parent", "iterations_total"}.

    Ctrl-C stops after the update under way: the generalist as it stands is saved and registered
    (its model.json and registry record marked "interrupted") and Interrupted says so; --resume
    continues it.
    """
    fam = resolve_family(family, store)  # an unknown family is named as such, not as one without data
    family = fam.name
    config = config or (resumed_config(store, family) if resume else LearningConfig())
    if seed is not None:
        torch.manual_seed(seed)
    snapshot = store.snapshot()
    replay, morphologies = family_replay(store, fam, morphology_ids, device,
                                         None if include_evaluation else DEFAULT_PURPOSE, config.graph_sac)
    params_per_node = fam.morphology(morphologies[0]).design_space.params_per_node
    parent, done_before = None, 0
    if resume:
        record = find_model(store, "generalist", family)
        folder = model_folder(store, record)
        check_architecture(resumed_config(store, family).graph_sac, config.graph_sac)
        gen, meta = load_generalist(folder, config.graph_sac, device=device)
        parent, done_before = record["model_id"], int(meta.get("iterations_total", 0))
    else:
        gen = Generalist(params_per_node, config.graph_sac, device)
    c = config.graph_sac
    n = planned_updates(store, family, config, iterations, resume)
    rng, generator = random.Random(seed), generator_on(device, seed)
    metrics: dict[str, float] = {}
    done = 0
    try:
        with stop_requests() as stop:  # Ctrl-C stops after a whole update, never inside one
            for it in range(1, n + 1):
                stats = gen.update(replay.sample(c.batch_per_graph, c.graphs_per_batch, rng=rng, generator=generator))
                done, stop.keeping = it, True
                if it % LOG_EVERY == 0 or it == n or stop.requested:
                    metrics = to_floats(stats)
                if progress is not None:
                    progress(it, metrics)
                if stop.requested:
                    break
    except KeyboardInterrupt as exc:  # in the first update: nothing to keep yet
        raise explain(exc, f"train-generalist {family}: stopped in the first update; nothing was saved") from None
    meta = {
        "family": family,
        "morphologies": morphologies,
        "buckets": [b.key for b in replay.buckets],
        "transitions": len(replay),
        "iterations": done,
        "iterations_total": done_before + done,
        "parent": parent,
        "seed": seed,
        "store_snapshot": snapshot,
        **({"interrupted": True, "iterations_planned": n} if stop.requested else {}),
    }
    model_id = save_model(store, "generalist", gen, meta, config, metrics)  # a second Ctrl-C here aborts
    if stop.requested:
        raise Interrupted(
            f"train-generalist {family}: stopped after {done} of {n} updates; saved and registered the generalist "
            f"{model_id} as it stands (marked interrupted); `sgmorph train-generalist --env {family} --resume` "
            f"makes the {n - done} updates left")
    return {"model_id": model_id, "family": family, "iterations": n, "morphologies": morphologies, "metrics": metrics,
            "parent": parent, "iterations_total": done_before + n}


def imagined_states(transitions: Transitions, size: int, generator: torch.Generator | None,
                    device: torch.device) -> ImaginedStates:
    """sample_imagined_states of stored `transitions` (on the host) for a distillation on
    `device`: the rows are drawn there, with `generator`, as sample_imagined_states draws them,
    and only those rows of the three fields it keeps are copied there, not every stored
    transition."""
    if len(transitions) == 0:
        return sample_imagined_states(transitions, size, generator)  # raises its DistillError
    idx = torch.randperm(len(transitions), generator=generator, device=device)[:size].cpu()
    return ImaginedStates(*(to_device(t[idx], device) for t in (transitions.obs_global, transitions.obs_nodes,
                                                                transitions.action)))


def distill_specialist(
    store: Store,
    morphology: Morphology,
    design: np.ndarray,
    config: LearningConfig | None = None,
    generalist_id: str | None = None,
    seed: int | None = None,
    progress: ProgressFn | None = None,
    device: torch.device = CPU,
) -> dict[str, Any]:
    """Pre-train a specialist for (G, ξ) from the family's newest generalist (or `generalist_id`)
    on `device`: the imagined states go there once, through pinned memory (imagined_states).

    Returns {"model_id", "family", "morphology", "generalist", "imagined_states", "metrics"}.
    """
    config = config or LearningConfig()
    generator = generator_on(device, seed)
    if seed is not None:
        torch.manual_seed(seed)
    try:
        record = find_model(store, "generalist", morphology.family, model_id=generalist_id)
        gen, _ = load_generalist(model_folder(store, record), device=device)
        snapshot = store.snapshot()
        transitions = store.load_transitions(morphology.family, morphology.id)
        states = imagined_states(transitions, config.distill.dataset_size, generator, device)
        specialist, metrics = distill(gen, morphology, design, states, config, progress, generator)
    except KeyboardInterrupt as exc:  # nothing is saved before the end: a rerun starts again
        raise explain(exc, "no specialist was saved; the same command distills it again from the start") from None
    meta = {
        "family": morphology.family,
        "morphology": morphology.id,
        "morphologies": [morphology.id],
        "design": [float(v) for v in design],
        "design_id": design_id(design),
        "generalist": record["model_id"],
        "imagined_states": len(states),
        "seed": seed,
        "store_snapshot": snapshot,
    }
    model_id = save_model(store, "specialist", specialist, meta, config, metrics)
    return {"model_id": model_id, "family": morphology.family, "morphology": morphology.id,
            "generalist": record["model_id"], "imagined_states": len(states), "metrics": metrics}
