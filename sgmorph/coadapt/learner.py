"""The generalist of a co-adaptation run, kept in memory between episodes and checkpointed
into the run's store (sgmorph.rl.models) so that distillation, the advisor and a restarted
run find it there.

Its replay holds one bucket per stored (G, ξ); after each episode the bucket of the
current design is reloaded from the store and `graph_sac.iters_per_episode` Graph-SAC updates run on
batches of the current design plus random others (paper: 128 transitions from each of
the current and 4 random (G, ξ)). The checkpoint records how many updates were made; a
restarted run makes the updates its last checkpoint missed before it goes on.
"""

from __future__ import annotations

import random
from typing import Any

import torch

from sgmorph.config import LearningConfig
from sgmorph.morphology import Morphology, design_id, find_family
from sgmorph.nn.checkpoint import load_meta
from sgmorph.nn.device import CPU, generator_on
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import load_generalist, model_folder, save_model
from sgmorph.rl.replay import Bucket, GraphReplay
from sgmorph.rl.training import buckets_of, design_bucket
from sgmorph.rl.updates import to_floats
from sgmorph.store import Store


class GeneralistLearner:
    """Graph-SAC over every (G, ξ) of a run's store, trained after each episode on `device`
    (networks, buckets and the batches' random rows all there)."""

    def __init__(self, store: Store, family: str, config: LearningConfig, run_id: str, seed: int,
                 device: torch.device = CPU) -> None:
        self.store, self.family, self.config, self.run_id = store, family, config, run_id
        self.device = device
        self.rng = random.Random(seed)
        self.generator = generator_on(device, seed)
        self.generalist: Generalist | None = None
        self.updates = 0
        self.pretrained = False
        self.buckets: dict[str, Bucket] = {}

    def restore(self) -> None:
        """Load the run's newest generalist checkpoint (if any, saved on whichever device) and
        every stored bucket onto the learner's device."""
        rows = [r for r in self.store.models() if r["kind"] == "generalist"]
        if rows:
            folder = model_folder(self.store, rows[-1])
            self.generalist, _ = load_generalist(folder, device=self.device)
            meta = load_meta(folder)
            self.updates = int(meta.get("coadapt_updates", 0))
            self.pretrained = bool(meta.get("coadapt_pretrained", False))
        stored = self.store.morphologies(self.family)
        if not stored:  # a new run: its store knows no family yet
            return
        family = find_family(self.family, self.store)
        for row in stored:
            for bucket in buckets_of(self.store, family.morphology(row["morphology"]), self.device,
                                     config=self.config.graph_sac):
                self.buckets[bucket.key] = bucket

    def refresh(self, morphology: Morphology, design: Any) -> str:
        """Reload the stored transitions of one (G, ξ) into its bucket; return the bucket key."""
        t = self.store.load_transitions(self.family, morphology.id, design_ids=[design_id(design)])
        bucket = design_bucket(morphology, torch.as_tensor(design, dtype=torch.float32), t, self.device,
                               self.config.graph_sac)
        self.buckets[bucket.key] = bucket
        return bucket.key

    def ensure_generalist(self, params_per_node: int) -> Generalist:
        """The generalist, created with fresh weights on first use."""
        if self.generalist is None:
            self.generalist = Generalist(params_per_node, self.config.graph_sac, self.device)
        return self.generalist

    def train(self, updates: int, current: str | None, params_per_node: int) -> dict[str, float]:
        """`updates` Graph-SAC updates (Algorithm 1: "Train generalists networks"), batches
        including the bucket `current`; returns the last losses, read from the device once."""
        gen = self.ensure_generalist(params_per_node)
        c = self.config.graph_sac
        keys = list(self.buckets)
        replay = GraphReplay([self.buckets[k] for k in keys])
        index = keys.index(current) if current in self.buckets else None
        stats: dict[str, torch.Tensor] = {}
        for _ in range(updates):
            stats = gen.update(replay.sample(c.batch_per_graph, c.graphs_per_batch, current=index, rng=self.rng,
                                             generator=self.generator))
        self.updates += updates
        return to_floats(stats)

    def pretrain(self, updates: int, params_per_node: int) -> None:
        """`updates` Graph-SAC updates on everything stored so far, once per run, before the
        generalist first advises (Scale.gnn_pretrain_iters)."""
        if not self.pretrained:
            self.train(updates, None, params_per_node)
            self.pretrained = True

    def save(self, cycle: int, metrics: dict[str, float] | None = None) -> str | None:
        """Checkpoint the generalist into the store (nothing before it exists); return its model id."""
        if self.generalist is None:
            return None
        meta = {"family": self.family, "morphologies": sorted({k.split("/")[0] for k in self.buckets}),
                "coadapt_run": self.run_id, "coadapt_cycle": cycle, "coadapt_updates": self.updates,
                "coadapt_pretrained": self.pretrained,
                "iterations_total": self.updates}
        return save_model(self.store, "generalist", self.generalist, meta, self.config, metrics)
