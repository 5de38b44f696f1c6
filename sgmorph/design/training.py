"""One training of a `verify` check: a design trained from scratch with one seed under one
budget and SAC settings, then evaluated (a job of sgmorph.jobs, local or on Ray).

A training is named by everything that changes what it gives: its family, graph, body
(identity hash), design and seed (`job_key`), in a folder named by the budget, the SAC
settings and TRAINING_CODE_VERSION (`training_digest`). Each keeps its episodes in a store
of its own and writes its result file last.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from sgmorph.config import SACConfig
from sgmorph.design.request import Budget
from sgmorph.jobs import Event, one_line
from sgmorph.measures import evaluation_return
from sgmorph.morphology import Morphology, design_id, find_family
from sgmorph.morphology.graph import identity_hash
from sgmorph.morphology.task import observation_size
from sgmorph.outputs import write_text_atomic
from sgmorph.store.provenance import EVALUATION, TRAINING

EVAL_SEED_BASE = 1_000_000
"""Reset seeds of evaluation episodes start here, apart from the training episodes' seeds."""
TRAINING_CODE_VERSION = 2
"""Bump when train_and_evaluate (or what it calls) trains or evaluates otherwise: the cached
trainings of the old code are then not reused."""


def training_digest(budget: Budget, sac: SACConfig) -> str:
    """Short hash naming what every training of a check reads besides its design and seed: the
    budget, the SAC settings and TRAINING_CODE_VERSION (the folder of the job results)."""
    text = json.dumps({"budget": asdict(budget), "sac": asdict(sac), "code": TRAINING_CODE_VERSION}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def training_record(budget: Budget, sac: SACConfig) -> dict[str, Any]:
    """What a check's JSON says of its trainings: the digest, the SAC settings, the code version."""
    return {"digest": training_digest(budget, sac), "sac": asdict(sac), "code_version": TRAINING_CODE_VERSION}


@dataclass(frozen=True)
class TrainingJob:
    """Train one design from scratch with one seed and evaluate it (a job of sgmorph.jobs)."""

    folder: str
    """<store>/verify/jobs/<training_digest>"""
    store: str
    family: str
    morphology: str
    identity: str
    """Identity hash of the graph's body (Morphology.identity)."""
    design: tuple[float, ...]
    seed: int
    budget: Budget
    sac: SACConfig = field(default_factory=SACConfig)
    threads: int = 1
    device: str = "cpu"

    @property
    def key(self) -> str:
        return job_key(self.family, self.morphology, self.identity, self.design, self.seed)

    @property
    def result_path(self) -> Path:
        return Path(self.folder) / f"{self.key}.json"


def job_key(family: str, morphology: str, identity: str, design: Sequence[float], seed: int) -> str:
    """The name of one training: family, graph, its body's identity hash, design id and seed."""
    return f"{family}-{morphology}-{identity}-{design_id(np.asarray(design, dtype=np.float64))}-s{seed}"


def body_hash(morphology: Morphology) -> str:
    """The identity hash of a graph's body, as a job key holds it."""
    return identity_hash(morphology.identity())


def train_and_evaluate(job: TrainingJob, report: Callable[[Event], None] | None = None) -> dict[str, Any]:
    """Train the job's design from scratch (a fresh specialist, `budget.episodes` episodes with
    `budget.updates` SAC updates after each), then run `budget.eval_episodes` deterministic
    episodes; their mean return is the design's evaluation return. The episodes go to the job's
    own store (training ones with purpose "training", evaluation ones "evaluation", with the
    budget in their provenance: a label, sgmorph.store.labels); the result file is written
    last, atomically. A change here that changes what a training gives bumps
    TRAINING_CODE_VERSION."""
    import torch

    from sgmorph.collect import collect
    from sgmorph.nn.device import resolve_device
    from sgmorph.rl.sac import Specialist
    from sgmorph.rl.specialist_policy import SpecialistPolicy, TrainedSpecialistPolicy
    from sgmorph.store import Store

    if job.threads > 0:
        torch.set_num_threads(job.threads)
    family = find_family(job.family, Store(job.store))
    morphology = family.morphology(job.morphology)
    x = np.asarray(job.design, dtype=np.float64)
    work = Path(job.folder) / job.key
    if work.exists():  # a job killed before its result: its episodes are redone from the start
        shutil.rmtree(work)
    store = Store(work)
    device = resolve_device(job.device)
    torch.manual_seed(job.seed)
    specialist = Specialist(observation_size(morphology.dof), morphology.dof, job.sac, device)
    policy = SpecialistPolicy(specialist, job.budget.updates, job.seed)

    def tick(event: dict[str, Any]) -> None:
        if report is not None:
            report({"run": job.key, "event": "episode", "episode": event["episode"], "return": event["return"]})

    trained = collect(store, morphology, x, job.budget.episodes, policy, seed=job.seed * 1000,
                      progress=tick, flush_every=job.budget.episodes, max_steps=job.budget.max_steps, purpose=TRAINING)
    specialist.actor.eval()
    returns: list[float] = []
    acting = TrainedSpecialistPolicy(specialist, None, deterministic=True)
    acting.provenance["budget"] = asdict(job.budget)  # the label's budget (sgmorph.store.labels)
    evaluated = collect(store, morphology, x, job.budget.eval_episodes, acting, seed=EVAL_SEED_BASE + job.seed * 1000,
                        progress=lambda e: returns.append(float(e["return"])), flush_every=job.budget.eval_episodes,
                        max_steps=job.budget.max_steps, purpose=EVALUATION)
    result = {"key": job.key, "morphology": job.morphology, "design": list(job.design), "seed": job.seed,
              "achieved": evaluation_return(returns), "eval_returns": returns,
              "train_mean_return": trained["mean_return"], "steps": trained["steps"] + evaluated["steps"]}
    write_text_atomic(job.result_path, json.dumps(result, sort_keys=True))
    return result


def execute_training(job: TrainingJob, report: Callable[[Event], None]) -> Event:
    """The job as sgmorph.jobs runs it: its end event, failed with its reason on any error."""
    report({"run": job.key, "event": "start", "pid": os.getpid()})
    try:
        result = train_and_evaluate(job, report)
    except Exception as exc:  # one training's failure is its own, the others go on
        return {"run": job.key, "event": "end", "state": "failed", "error": one_line(exc)}
    return {"run": job.key, "event": "end", "state": "finished", "result": result}
