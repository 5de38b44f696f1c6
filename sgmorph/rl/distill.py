"""GNN-to-MLP transfer for a new (G, ξ) (paper, "GNN-to-MLP Transfer Learning"; Appendix table (c)).

Imagined states are stored states of robots with the same graph G (any design), with
their design replaced by the new ξ. The generalist labels each with its per-node
Gaussian and its node-averaged Q; the specialist's actor is trained on
KL(π_MLP ‖ π_GNN) (Eq. Transf::policy) and its twin critic on the L2 distance to the
GNN's Q (Eq. Transf::value). Targets are computed once, in chunks, before training.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch import Tensor

from sgmorph.config import LearningConfig
from sgmorph.errors import SgmorphError
from sgmorph.interrupts import explain
from sgmorph.morphology import Morphology
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.nn.heads import gaussian_kl, sample_tanh_gaussian
from sgmorph.nn.precision import matmul_precision
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import flat_obs
from sgmorph.rl.sac import Specialist
from sgmorph.rl.updates import make_adam, to_floats

ProgressFn = Callable[[int, dict[str, float]], None]


class DistillError(SgmorphError):
    """Distillation cannot start (no stored states of the graph, a generalist of another family...)."""


@dataclass(frozen=True)
class ImaginedStates:
    """States of robots with the graph of the new one: obs_global [S, 5], obs_nodes [S, N, 2], stored action [S, N]."""

    obs_global: Tensor
    obs_nodes: Tensor
    action: Tensor

    def __len__(self) -> int:
        return int(self.obs_global.shape[0])


@dataclass(frozen=True)
class TransferTargets:
    """What the generalist says about the new (G, ξ) at each imagined state."""

    obs: Tensor  # [S, 5 + 2N] the specialist's flat observation
    action: Tensor  # [S, N] the action the Q target is taken at
    mean: Tensor  # [S, N] GNN pre-tanh mean per node
    log_std: Tensor  # [S, N]
    q: Tensor  # [S] node-averaged GNN Q (min over twins)


def transfer_policy_loss(mean: Tensor, log_std: Tensor, gnn_mean: Tensor, gnn_log_std: Tensor) -> Tensor:
    """Eq. Transf::policy: KL(π_MLP(·|s) ‖ π_GNN(·|s, ξ, G)), summed over action dims, batch mean."""
    return gaussian_kl(mean, log_std, gnn_mean, gnn_log_std).sum(-1).mean()


def transfer_q_loss(q: Tensor, gnn_q: Tensor) -> Tensor:
    """Eq. Transf::value: ||1/N Σ_i Q^GNN_i(s, a) - Q^MLP(s, a)||², batch mean, summed over twins [K, B]."""
    return (q - gnn_q).square().mean(dim=-1).sum()


def sample_imagined_states(transitions, size: int, generator: torch.Generator | None = None) -> ImaginedStates:
    """Up to `size` distinct random stored transitions (obs_global, obs_nodes, action) of one graph
    (drawn on the transitions' device, `generator` on that device)."""
    m = len(transitions)
    if m == 0:
        raise DistillError("no stored states of this graph to imagine from; collect episodes of it first")
    idx = torch.randperm(m, generator=generator, device=transitions.obs_global.device)[:size]
    return ImaginedStates(transitions.obs_global[idx], transitions.obs_nodes[idx], transitions.action[idx])


@torch.no_grad()
def gnn_targets(
    generalist: Generalist,
    morphology: Morphology,
    design: np.ndarray,
    states: ImaginedStates,
    stored_action_fraction: float,
    chunk_size: int,
    generator: torch.Generator | None = None,
    precision: str = "auto",
) -> TransferTargets:
    """Label imagined states with the GNN's policy and Q for design ξ (batched, chunk by chunk, on
    the generalist's device, where the states are).

    The Q target is taken at the stored action for a share `stored_action_fraction` of the
    states and at an action sampled from the GNN policy for the others.
    """
    device = generalist.device
    feats = design_features(morphology.design_space, np.asarray(design)[None])[0].to(device)
    parts: list[tuple[Tensor, ...]] = []
    for g, nodes, stored in zip(*(t.split(chunk_size) for t in (states.obs_global, states.obs_nodes, states.action))):
        batch = GraphBatch.from_morphology(morphology, g, nodes, feats)
        with matmul_precision(precision, device):
            mean, log_std = generalist.policy(batch)
            sampled = sample_tanh_gaussian(mean, log_std)[0].reshape(stored.shape)
            keep = torch.rand(stored.shape[0], 1, generator=generator, device=device) < stored_action_fraction
            action = torch.where(keep, stored, sampled)
            q = generalist.q(batch, action.reshape(-1))
        parts.append((flat_obs(g, nodes), action, mean.reshape(stored.shape), log_std.reshape(stored.shape), q))
    obs, action, mean, log_std, q = (torch.cat(p) for p in zip(*parts))
    return TransferTargets(obs, action, mean, log_std, q)


def distill(
    generalist: Generalist,
    morphology: Morphology,
    design: np.ndarray,
    states: ImaginedStates,
    config: LearningConfig | None = None,
    progress: ProgressFn | None = None,
    generator: torch.Generator | None = None,
) -> tuple[Specialist, dict[str, float]]:
    """A specialist for (G, ξ) pre-trained from the generalist, on the generalist's device (the
    states must be there; `generator` too); returns it and the final losses."""
    config = config or LearningConfig()
    c = config.distill
    if generalist.params_per_node != morphology.design_space.params_per_node:
        raise DistillError(
            f"the generalist takes {generalist.params_per_node} design parameters per node, "
            f"morphology {morphology.id!r} has {morphology.design_space.params_per_node}"
        )
    targets = gnn_targets(
        generalist, morphology, design, states, c.stored_action_fraction, c.chunk_size, generator, c.precision
    )
    n = morphology.dof
    device = generalist.device
    specialist = Specialist(targets.obs.shape[1], n, config.sac, device)
    optimizer = make_adam(
        [(specialist.actor.parameters(), c.actor_lr), (specialist.critic.parameters(), c.critic_lr)]
    )
    done = 0
    try:
        for it in range(1, c.iterations + 1):
            idx = torch.randint(len(states), (c.batch_size,), generator=generator, device=device)
            with matmul_precision(c.precision, device):
                mean, log_std = specialist.policy(targets.obs[idx])
                policy_loss = transfer_policy_loss(mean, log_std, targets.mean[idx], targets.log_std[idx])
                q_loss = transfer_q_loss(specialist.q(targets.obs[idx], targets.action[idx]), targets.q[idx])
            optimizer.zero_grad(set_to_none=True)
            (policy_loss + q_loss).backward()
            optimizer.step()
            done = it
            if progress is not None and (it % 100 == 0 or it == c.iterations):
                progress(it, to_floats({"kl": policy_loss, "q_loss": q_loss}))
    except KeyboardInterrupt as exc:
        raise explain(exc, f"distill stopped after {done} of {c.iterations} transfer updates") from None
    specialist.critic_target.load_state_dict(specialist.critic.state_dict())
    return specialist, (to_floats({"kl": policy_loss, "q_loss": q_loss}) if c.iterations > 0 else {})
