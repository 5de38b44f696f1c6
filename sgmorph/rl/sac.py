"""MLP Soft Actor-Critic, the specialist (paper, "Background: Soft Actor Critic"; Appendix table (a)).

Read top to bottom: the soft TD target and the two losses (Eq. SAC::value, Eq. SAC::policy),
then the networks and the update. Both losses are computed from the same batch before one
optimiser step (as in rlkit, the code base of the paper's authors); the critic is frozen
while it scores the policy's actions, so the policy loss trains the actor alone, and one
autograd backward pass serves both losses.
"""

from __future__ import annotations

from typing import Any, Callable

import torch
from torch import Tensor

from sgmorph.config import SACConfig
from sgmorph.nn.device import CPU
from sgmorph.nn.heads import sample_tanh_gaussian, split_mean_log_std
from sgmorph.nn.mlp import MLP, TwinMLP
from sgmorph.nn.precision import matmul_precision
from sgmorph.rl.replay import Batch
from sgmorph.rl.core import ActorCritic
from sgmorph.rl.updates import frozen, soft_update


def sac_q_target(
    reward: Tensor, terminated: Tensor, next_q: Tensor, next_log_prob: Tensor, gamma: float, alpha: float
) -> Tensor:
    """The soft TD target of Eq. SAC::value: r + γ (1 - done) (min Q̂(s', a') - α log π(a' | s'))."""
    return reward + gamma * (1.0 - terminated) * (next_q - alpha * next_log_prob)


def sac_q_loss(q: Tensor, target: Tensor) -> Tensor:
    """Eq. SAC::value: 1/2 ||Q(s, a) - target||², averaged over the batch, summed over the twin Qs [K, B]."""
    return 0.5 * (q - target).square().mean(dim=-1).sum()


def sac_policy_loss(q_of_policy_action: Tensor, log_prob: Tensor, alpha: float) -> Tensor:
    """Eq. SAC::policy: -Q(s, a) + α log π(a | s) with a ~ π(· | s) reparameterised, batch mean."""
    return (alpha * log_prob - q_of_policy_action).mean()


class Specialist(ActorCritic):
    """MLP SAC for one robot: tanh-Gaussian actor, twin Q critic (one ensemble module) with targets.

    Observations are the flat [5 + 2N] vectors of the simulator; actions are [N] in [-1, 1].
    α = config.alpha / N (paper: α_MLP = α_GNN / N). The networks live on `device`; batches
    must be there too.
    """

    def __init__(self, obs_dim: int, action_dim: int, config: SACConfig | None = None, device: torch.device = CPU) -> None:
        self.config = c = config or SACConfig()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.alpha = c.alpha / action_dim
        super().__init__(MLP(obs_dim, c.hidden, 2 * action_dim), lambda: TwinMLP(obs_dim + action_dim, c.hidden, 1),
                         c, device)

    def policy(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """(mean, log_std) [B, N] of the pre-tanh Gaussian."""
        c = self.config
        return split_mean_log_std(self.actor(obs), c.log_std_min, c.log_std_max)

    def q(self, obs: Tensor, action: Tensor, target: bool = False) -> Tensor:
        """Twin Q values [2, B] (of the target networks with target=True)."""
        net = self.critic_target if target else self.critic
        return net(torch.cat([obs, action], dim=-1)).squeeze(-1)

    @torch.no_grad()
    def act(self, obs: Tensor, deterministic: bool = False) -> Tensor:
        """Actions [B, N] in [-1, 1] for observations [B, obs_dim]."""
        return sample_tanh_gaussian(*self.policy(obs), deterministic=deterministic)[0]

    def update(
        self,
        batch: Batch,
        policy_penalty: Callable[[Tensor, Tensor], Tensor] | None = None,
        penalty_weight: float = 1.0,
    ) -> dict[str, Tensor]:
        """One SAC update of actor, twin critic and targets from one batch; returns the losses
        as 0-d tensors on the device, so that a loop of updates never waits for the device
        (sgmorph.rl.updates.to_floats reads them once).

        policy_penalty(mean, log_std) -> scalar, if given, is added to the policy loss times
        penalty_weight (e.g. a KL prior towards the generalist) and reported as "penalty".
        The gradients stay in .grad after the step.
        """
        c = self.config
        with matmul_precision(c.precision, self.device):
            with torch.no_grad():
                next_action, next_log_prob = sample_tanh_gaussian(*self.policy(batch.next_obs))
                next_q = self.q(batch.next_obs, next_action, target=True).min(dim=0).values
                target = sac_q_target(batch.reward, batch.terminated, next_q, next_log_prob.sum(-1), c.gamma, self.alpha)
            q_loss = sac_q_loss(self.q(batch.obs, batch.action), target)
            mean, log_std = self.policy(batch.obs)
            action, log_prob = sample_tanh_gaussian(mean, log_std)
            with frozen(self.critic):
                q_pi = self.q(batch.obs, action).min(dim=0).values
            policy_loss = sac_policy_loss(q_pi, log_prob.sum(-1), self.alpha)
            logged = {"q_loss": q_loss, "policy_loss": policy_loss, "q": q_pi.mean()}
            if policy_penalty is not None:
                penalty = policy_penalty(mean, log_std)
                policy_loss = policy_loss + penalty_weight * penalty
                logged.update(policy_loss=policy_loss, penalty=penalty)
        self.optimizer.zero_grad(set_to_none=True)
        (q_loss + policy_loss).backward()
        self.optimizer.step()
        soft_update(self.critic_target, self.critic, c.tau)
        return {k: v.detach() for k, v in logged.items()}

    def describe(self) -> dict[str, Any]:
        """Shapes needed to rebuild the networks from a checkpoint."""
        return {"obs_dim": self.obs_dim, "action_dim": self.action_dim}
