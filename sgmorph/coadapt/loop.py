"""Algorithm 1 of the paper (SG-MOrph, section "Fast Co-Adaptation with GNNs") and the
baselines of its ablation, as one resumable loop over a run's store.

    from sgmorph.coadapt import RunSpec, coadapt, make_scale
    coadapt("out/runs", RunSpec("halfcheetah", "sgmorph", "tiny", make_scale("tiny"), seed=0))

Everything the loop needs to go on after a kill is in the run's store: the episodes
(counted per cycle by their reset seeds, see sgmorph.coadapt.plan), the advisor's choice
for each exploitation cycle (`proposals`, written before the first episode), and
checkpoints of the specialist and the generalist (`models`, every `checkpoint_every`
episodes and at the end of each cycle). Episodes are committed one by one
(flush_every=1), so a kill loses at most the episode being run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from sgmorph.coadapt.learner import GeneralistLearner
from sgmorph.coadapt.plan import (
    METHOD_TABLE,
    Cycle,
    RunSpec,
    committed_episodes,
    cycle_at,
    generalist_start_cycle,
    num_cycles,
    open_run,
    pool_graphs,
    recorded_choice,
)
from sgmorph.coadapt.policies import GeneralistPolicy
from sgmorph.coadapt.predictor import predictor_ranking
from sgmorph.coadapt.results import record_device, run_results
from sgmorph.coadapt.scales import Scale
from sgmorph.coadapt.specialists import cycle_specialist, save_specialist, specialist_collector
from sgmorph.collect import Policy, collect
from sgmorph.config import LearningConfig
from sgmorph.design.advisor import SearchSettings, propose
from sgmorph.interrupts import explain
from sgmorph.morphology import Morphology
from sgmorph.nn.device import CPU, describe_device
from sgmorph.store import Store

Progress = Callable[[dict[str, Any]], None]
"""progress(event): {"event": "pretrain", "updates": n} before the generalist's pretraining,
{"event": "cycle", ...} when a cycle starts, {"event": "episode", ...} after each episode."""


def learning_config(scale: Scale, precision: str = "auto") -> LearningConfig:
    """The paper's hyperparameters with the scale's overrides (and one precision for all)."""
    return scale.config(precision)


def coadapt(runs: str | Path, spec: RunSpec, progress: Progress | None = None, threads: int = 0,
            device: torch.device = CPU) -> dict[str, Any]:
    """Run (or continue) one co-adaptation run to its last cycle; return its results.

    The networks train on `device`; a run started on one device continues on another (its
    checkpoints load anywhere), and coadapt.json lists every device the run has used.

    Algorithm 1, top to bottom: the initial pool, then for each cycle the design (initial
    pool / exploitation with the advisor / exploration at random), the transfer to the
    specialist, and per episode: collect, train the specialist, train the generalist.
    On Ctrl-C, Interrupted says what the run kept and where the same command resumes it.
    """
    try:
        return _run(runs, spec, progress, threads, device)
    except KeyboardInterrupt as exc:
        raise explain(exc, rerun_note(Store(Path(runs) / spec.run_id), spec)) from None


def rerun_note(store: Store, spec: RunSpec) -> str:
    """What an interrupted run kept (its committed episodes, its checkpoints) and what rerunning does."""
    if not store.root.is_dir():
        return f"coadapt run {spec.run_id} wrote nothing yet; the same command starts it"
    store.refresh()
    done = committed_episodes(store)
    total = num_cycles(spec)
    at = next((i for i in range(total) if done.get(i, 0) < cycle_at(spec, i).episodes), total)
    where = (f"at cycle {at + 1} of {total}, episode {done.get(at, 0) + 1}" if at < total
             else "with its last checkpoint")
    return (f"coadapt run {spec.run_id} keeps its {sum(done.values())} committed episodes and the checkpoints "
            f"saved so far in {store.root}; the same command resumes it {where} "
            "(redoing the updates made since the last checkpoint)")


def _run(runs: str | Path, spec: RunSpec, progress: Progress | None, threads: int,
         device: torch.device) -> dict[str, Any]:
    """coadapt() without the Ctrl-C note."""
    if threads > 0:
        torch.set_num_threads(threads)
    s, method = spec.scale, METHOD_TABLE[spec.method]
    config = learning_config(s, spec.precision)
    graphs = pool_graphs(spec.family, s)
    store = open_run(runs, spec)  # after every check that needs no store: a refused run leaves no folder
    record_device(store.root, describe_device(device))
    params_per_node = graphs[0].design_space.params_per_node
    uses_generalist = method.learns_generalist
    learner = GeneralistLearner(store, spec.env, config, spec.run_id, spec.seed, device)
    gnn_from = generalist_start_cycle(spec)
    done = committed_episodes(store)
    if uses_generalist:
        learner.restore()  # "Initialize empty set of replay buffers", or what a killed run left
        due = (config.graph_sac.iters_per_episode * sum(n for c, n in done.items() if c >= gnn_from)
               + (s.gnn_pretrain_iters if learner.pretrained else 0) - learner.updates)
        if due > 0:
            learner.train(due, None, params_per_node)  # updates made after its last checkpoint
    total = num_cycles(spec)
    for i in range(total):
        cycle = cycle_at(spec, i)
        have = done.get(i, 0)
        if have >= cycle.episodes:
            continue
        # "Select new morphology": initial pool and exploration designs come from the plan;
        # exploitation asks the advisor once and records the choice before any episode.
        morphology, design = cycle.morphology, cycle.design
        if uses_generalist and cycle.kind != "initial" and not learner.pretrained:
            # trained on the initial pool before the generalist first advises or transfers
            if progress is not None:
                progress({"event": "pretrain", "updates": s.gnn_pretrain_iters})
            learner.pretrain(s.gnn_pretrain_iters, params_per_node)
            learner.save(i)
        if cycle.kind == "exploit":
            morphology, design = exploit_design(store, spec, cycle, graphs, device)
        if progress is not None:
            progress({"event": "cycle", "cycle": i + 1, "cycles": total, "kind": cycle.kind,
                      "morphology": morphology.id, "design": [float(v) for v in design],
                      "episodes": cycle.episodes, "done": have})
        # "Initialize and transfer policy and q-values from generalists to specialists"
        # (SG-MOrph, predictor); from scratch for the initial pool, random and no-transfer;
        # the generalist itself collects for GNN-only.
        specialist = None
        if method.generalist_acts and cycle.kind != "initial":
            policy: Policy = GeneralistPolicy(learner.ensure_generalist(params_per_node), morphology, design)
        else:
            transfer = cycle.kind != "initial" and method.transfer
            specialist, trained = cycle_specialist(store, morphology, design, i, transfer, config, cycle.seed, device)
            policy = specialist_collector(store, morphology, design, specialist, config, cycle.seed,
                                          learner.generalist, spec.gnn_prior if cycle.kind != "initial" else 0.0)
            policy.train((have - trained) * config.sac.train_iters)  # the updates its checkpoint had not made

        def after_episode(event: dict[str, Any], cycle: Cycle = cycle, morphology: Morphology = morphology,
                          design: np.ndarray = design) -> None:
            # the specialist trained in policy.observe(); now "Train generalists networks"
            k = have + event["episode"]
            gnn: dict[str, float] = {}
            if uses_generalist:
                key = learner.refresh(morphology, design)
                if cycle.index >= gnn_from:
                    gnn = learner.train(config.graph_sac.iters_per_episode, key, params_per_node)
            if k % s.checkpoint_every == 0 and k < cycle.episodes:
                if specialist is not None:
                    save_specialist(store, specialist, morphology, design, config, spec.run_id, cycle.index, k)
                learner.save(cycle.index, gnn)
            if progress is not None:
                progress({"event": "episode", "cycle": cycle.index + 1, "episode": k, "episodes": cycle.episodes,
                          "return": event["return"], **{f"gnn_{n}": v for n, v in gnn.items()}})

        # "for x episodes: collect, add to the replay, train specialists, train generalists"
        collect(store, morphology, design, cycle.episodes - have, policy, seed=cycle.seed + have,
                progress=after_episode, flush_every=1, max_steps=s.max_steps)
        if uses_generalist:
            learner.ensure_generalist(params_per_node)
            learner.save(i)
    return run_results(store.root)


def exploit_design(store: Store, spec: RunSpec, cycle: Cycle, graphs: list[Morphology],
                   device: torch.device = CPU) -> tuple[Morphology, np.ndarray]:
    """"Morphology Exploitation": the design recorded for this cycle, else optimise a design per
    graph (PSO of Eq. mopt on `device`, or of the GNN predictor), rank, select by rank, and record all rows."""
    row = recorded_choice(store, spec.run_id, cycle.index)
    if row is None:
        s, seed = spec.scale, spec.seed * 1000 + cycle.index
        if METHOD_TABLE[spec.method].advisor == "predictor":
            ranked, selected = predictor_ranking(store, graphs, s.particles, s.pso_iters, seed)
            rows = [{"rank": r, "family": c["morphology"].family, "morphology": c["morphology"].id,
                     "dof": c["morphology"].dof, "design": [float(v) for v in c["design"]],
                     "params": c["morphology"].design_space.as_dict(c["design"]), "score": c["score"],
                     "model_id": "gnn-predictor"} for r, c in enumerate(ranked, start=1)]
        else:
            settings = SearchSettings(particles=s.particles, pso_iters=s.pso_iters, start_states=s.start_states,
                                      seed=seed, precision=spec.precision)
            proposal = propose(store, spec.env, top=len(graphs), select="rank", graphs=[g.id for g in graphs],
                               settings=settings, record=False, device=device)
            selected = proposal.selected
            rows = proposal.record_rows()
        snapshot = store.snapshot()
        for r in rows:
            r.update(snapshot=snapshot, selection="rank", run=spec.run_id, cycle=cycle.index,
                     selected=r["rank"] == selected, method=spec.method)
            r["params"] = json.loads(json.dumps(r["params"]))
        store.append_proposals(rows)
        row = recorded_choice(store, spec.run_id, cycle.index)
    return spec.family.morphology(row["morphology"]), np.asarray(row["design"], dtype=np.float64)
