"""The policies that collect in a co-adaptation run, as `collect` policies (act / observe).

- the specialist (sgmorph.rl.specialist_policy.SpecialistPolicy): MLP SAC trained online;
- `PriorSpecialistPolicy`: the same with a KL prior towards the generalist's policy in
  every update (`--gnn-prior WEIGHT`; the paper's "Limitations, Dirty Laundry and Future
  Work": "placing a prior on the MLP policies forcing them to stay in the vicinity of
  the GNN policy ... in the action space");
- `GeneralistPolicy`: the generalist acting on the robot itself (the GNN-only baseline).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from sgmorph.morphology import Morphology
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.rl.distill import transfer_policy_loss
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import Batch
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.rl.updates import to_floats
from sgmorph.store import Episode

LABEL_CHUNK = 8192
"""Replay states per generalist forward pass when labelling them with the GNN policy."""


class GeneralistPolicy:
    """The generalist's per-node tanh-Gaussian policy on one (G, ξ); it is trained elsewhere
    (after each episode, by the run's GeneralistLearner), so observe() does nothing."""

    name = "graph-sac"

    def __init__(self, generalist: Generalist, morphology: Morphology, design: np.ndarray) -> None:
        self.generalist, self.morphology = generalist, morphology
        self.features = design_features(morphology.design_space, torch.as_tensor(design, dtype=torch.float32,
                                                                                 device=generalist.device))

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """A per-node action [N] in [-1, 1] for a flat observation [5 + 2N]."""
        x = torch.as_tensor(obs, dtype=torch.float32).to(self.generalist.device)
        n = self.morphology.dof
        batch = GraphBatch.from_morphology(self.morphology, x[None, :5], x[5:].reshape(1, n, 2), self.features)
        return self.generalist.act(batch, deterministic).cpu().numpy()

    def observe(self, episode: Episode) -> dict[str, float] | None:
        return None


def prior_update(specialist: Specialist, batch: Batch, gnn_mean: Tensor, gnn_log_std: Tensor,
                 weight: float) -> dict[str, Tensor]:
    """One SAC update (Eqs. SAC::value, SAC::policy) whose policy loss adds
    weight * KL(π_MLP(·|s) ‖ π_GNN(·|s, ξ, G)) (the KL of Eq. Transf::policy) on the batch states;
    the losses as 0-d tensors on the device (Specialist.update)."""
    stats = specialist.update(
        batch, lambda mean, log_std: transfer_policy_loss(mean, log_std, gnn_mean, gnn_log_std), weight
    )
    stats["kl_prior"] = stats.pop("penalty")
    return stats


class PriorSpecialistPolicy(SpecialistPolicy):
    """The specialist, trained online with a KL prior towards the generalist's policy.

    After each episode every replay state is labelled with the generalist's current
    per-node Gaussian (one batched pass), then the `train_iters` updates use prior_update.
    """

    name = "sac+gnn-prior"

    def __init__(self, specialist: Specialist, train_iters: int, generalist: Generalist, morphology: Morphology,
                 design: np.ndarray, weight: float, seed: int | None = None) -> None:
        super().__init__(specialist, train_iters, seed)
        self.generalist, self.morphology, self.weight = generalist, morphology, weight
        self.features = design_features(morphology.design_space, torch.as_tensor(design, dtype=torch.float32,
                                                                                 device=self.device))

    @torch.no_grad()
    def _labels(self) -> tuple[Tensor, Tensor]:
        """The generalist's (mean, log_std) [size, N] at every replay state."""
        n, obs = self.morphology.dof, self.replay.obs[: self.replay.size]
        means, log_stds = [], []
        for chunk in obs.split(LABEL_CHUNK):
            batch = GraphBatch.from_morphology(self.morphology, chunk[:, :5], chunk[:, 5:].reshape(-1, n, 2), self.features)
            mean, log_std = self.generalist.policy(batch)
            means.append(mean.reshape(-1, n))
            log_stds.append(log_std.reshape(-1, n))
        return torch.cat(means), torch.cat(log_stds)

    def train(self, updates: int) -> dict[str, float] | None:
        """`updates` prior updates on random replay batches (observe() calls this); the last losses,
        read from the device once."""
        if updates == 0:
            return None
        gnn_mean, gnn_log_std = self._labels()
        metrics: dict[str, Tensor] = {}
        for _ in range(updates):
            idx = self.replay.indices(self.specialist.config.batch_size, self.generator)
            metrics = prior_update(self.specialist, self.replay.batch(idx), gnn_mean[idx], gnn_log_std[idx], self.weight)
        return to_floats(metrics)
