"""MLP Soft Actor-Critic, the specialist (paper, "Background: Soft Actor Critic"; Appendix table (a)).

Read top to bottom: the two losses (Eq. SAC::value, Eq. SAC::policy) and their gradients,
then the networks and the update. Both losses are computed from the same batch before one
optimiser step (as in rlkit, the code base of the paper's authors): the critic is
evaluated once on the stacked rows (s, a) and (s, π(s)), and only the first half sends
gradients to its weights, so the policy loss trains the actor alone and one backward
pass serves both losses.

In float32 that backward pass is written out by hand (`Specialist._update_by_hand`,
with the layers' part in sgmorph.nn.mlp.MLP.backward_by_hand): for layers of 200 units on
256 rows autograd's bookkeeping costs as much as the products, and the hand-written pass
runs the actor once on [s; s'] (docs/decisions.md). With bfloat16 products the update
goes through autograd under autocast (`_update_autograd`); tests/test_sac.py checks that
both give the same gradients in float32.
"""

from __future__ import annotations

from typing import Any, Callable

import torch
from torch import Tensor

from sgmorph.config import SACConfig
from sgmorph.nn.heads import (
    sample_tanh_gaussian,
    split_mean_log_std,
    split_mean_log_std_backward,
    tanh_gaussian_backward,
    tanh_gaussian_from_noise,
)
from sgmorph.nn.mlp import MLP, TwinMLP
from sgmorph.nn.precision import matmul_precision, resolve_precision
from sgmorph.rl.replay import Batch
from sgmorph.rl.updates import load_module_tensors, make_adam, module_tensors, soft_update


def sac_q_target(
    reward: Tensor, terminated: Tensor, next_q: Tensor, next_log_prob: Tensor, gamma: float, alpha: float
) -> Tensor:
    """The soft TD target of Eq. SAC::value: r + γ (1 - done) (min Q̂(s', a') - α log π(a' | s'))."""
    return reward + gamma * (1.0 - terminated) * (next_q - alpha * next_log_prob)


def sac_q_loss(q: Tensor, target: Tensor) -> Tensor:
    """Eq. SAC::value: 1/2 ||Q(s, a) - target||², averaged over the batch, summed over the twin Qs [K, B]."""
    return 0.5 * (q - target).square().mean(dim=-1).sum()


def sac_q_loss_grad(q: Tensor, target: Tensor) -> Tensor:
    """d sac_q_loss / dq [K, B]."""
    return (q - target) / q.shape[-1]


def sac_policy_loss(q_of_policy_action: Tensor, log_prob: Tensor, alpha: float) -> Tensor:
    """Eq. SAC::policy: -Q(s, a) + α log π(a | s) with a ~ π(· | s) reparameterised, batch mean."""
    return (alpha * log_prob - q_of_policy_action).mean()


def sac_policy_loss_grads(smaller: Tensor, twins: int, alpha: float) -> tuple[Tensor, float]:
    """(d/d twin Q [K, B], d/d log π per transition) of sac_policy_loss applied to the min of
    K twin Qs, whose indices [B] `smaller` are (torch.min's): -1/B flows to the smaller twin."""
    n = smaller.shape[0]
    grad_q = (torch.arange(twins).unsqueeze(-1) == smaller).float() * (-1.0 / n)
    return grad_q, alpha / n


class Specialist:
    """MLP SAC for one robot: tanh-Gaussian actor, twin Q critic (one ensemble module) with targets.

    Observations are the flat [5 + 2N] vectors of the simulator; actions are [N] in [-1, 1].
    α = config.alpha / N (paper: α_MLP = α_GNN / N).
    """

    def __init__(self, obs_dim: int, action_dim: int, config: SACConfig | None = None) -> None:
        self.config = config or SACConfig()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.alpha = self.config.alpha / action_dim
        self.actor = MLP(obs_dim, self.config.hidden, 2 * action_dim)
        self.critic = TwinMLP(obs_dim + action_dim, self.config.hidden, 1)
        self.critic_target = TwinMLP(obs_dim + action_dim, self.config.hidden, 1)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.optimizer = make_adam(
            [(self.actor.parameters(), self.config.actor_lr), (self.critic.parameters(), self.config.critic_lr)]
        )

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
        by_hand: bool | None = None,
    ) -> dict[str, float]:
        """One SAC update of actor, twin critic and targets from one batch; returns the losses.

        policy_penalty(mean, log_std) -> scalar, if given, is added to the policy loss times
        penalty_weight (e.g. a KL prior towards the generalist) and reported as "penalty".
        by_hand: the hand-written backward pass (float32 only), or autograd's (False); by
        default the former whenever the precision resolves to float32. The gradients stay in
        .grad after the step.
        """
        float32 = resolve_precision(self.config.precision) == "float32"
        if by_hand is None:
            by_hand = float32
        elif by_hand and not float32:
            raise ValueError("the hand-written backward pass is float32 only")
        if by_hand:
            logged = self._update_by_hand(batch, policy_penalty, penalty_weight)
        else:
            logged = self._update_autograd(batch, policy_penalty, penalty_weight)
        self.optimizer.step()
        soft_update(self.critic_target, self.critic, self.config.tau)
        return dict(zip(logged, torch.stack(list(logged.values())).tolist()))  # one conversion, not one per value

    def _update_autograd(
        self, batch: Batch, policy_penalty: Callable[[Tensor, Tensor], Tensor] | None, penalty_weight: float
    ) -> dict[str, Tensor]:
        """Both losses and their gradients (left in .grad) through autograd, under matmul_precision."""
        c = self.config
        with matmul_precision(c.precision):
            with torch.no_grad():
                next_action, next_log_prob = sample_tanh_gaussian(*self.policy(batch.next_obs))
                next_q = self.q(batch.next_obs, next_action, target=True).min(dim=0).values
                target = sac_q_target(
                    batch.reward, batch.terminated, next_q, next_log_prob.sum(-1), c.gamma, self.alpha
                )
            mean, log_std = self.policy(batch.obs)
            action, log_prob = sample_tanh_gaussian(mean, log_std)
            # one critic pass over [(s, a); (s, π(s))]: weight gradients from the first half only
            rows = torch.cat([torch.cat([batch.obs, batch.action], -1), torch.cat([batch.obs, action], -1)])
            q_data, q_policy = self.critic(rows, weight_grad="first_half").squeeze(-1).chunk(2, dim=-1)
            q_loss = sac_q_loss(q_data, target)
            q_pi = q_policy.min(dim=0).values
            policy_loss = sac_policy_loss(q_pi, log_prob.sum(-1), self.alpha)
            penalty = None if policy_penalty is None else policy_penalty(mean, log_std)
            if penalty is not None:
                policy_loss = policy_loss + penalty_weight * penalty
        self.optimizer.zero_grad(set_to_none=True)
        (q_loss + policy_loss).backward()
        logged = {"q_loss": q_loss, "policy_loss": policy_loss, "q": q_pi.mean()}
        if penalty is not None:
            logged["penalty"] = penalty
        return {k: v.detach() for k, v in logged.items()}

    @torch.no_grad()
    def _update_by_hand(
        self, batch: Batch, policy_penalty: Callable[[Tensor, Tensor], Tensor] | None, penalty_weight: float
    ) -> dict[str, Tensor]:
        """The float32 losses of _update_autograd with their gradients written into .grad by hand.

        Draws the same noise in the same order, so both give the same update for one seed.
        """
        c, n, d = self.config, batch.obs.shape[0], self.obs_dim
        # the actor once on [s; s']: the s' rows give the target's actions, the s rows the policy loss
        out, actor_inputs = self.actor.forward_saving_inputs(torch.cat([batch.obs, batch.next_obs]))
        mean, log_std = split_mean_log_std(out, c.log_std_min, c.log_std_max)
        next_action, next_log_prob = sample_tanh_gaussian(mean[n:], log_std[n:])
        next_q = self.q(batch.next_obs, next_action, target=True).min(dim=0).values
        target = sac_q_target(batch.reward, batch.terminated, next_q, next_log_prob.sum(-1), c.gamma, self.alpha)
        mean, log_std = mean[:n], log_std[:n]
        eps = torch.randn_like(mean)
        action, log_prob = tanh_gaussian_from_noise(mean, log_std, eps)
        rows = torch.cat([torch.cat([batch.obs, batch.action], -1), torch.cat([batch.obs, action], -1)])
        passes = [member.forward_saving_inputs(rows) for member in self.critic.members]
        q = torch.stack([q_rows.squeeze(-1) for q_rows, _ in passes])  # [K, 2B]
        q_data, q_policy = q[:, :n], q[:, n:]
        q_loss = sac_q_loss(q_data, target)
        q_pi, smaller = q_policy.min(dim=0)
        policy_loss = sac_policy_loss(q_pi, log_prob.sum(-1), self.alpha)
        grad_q_policy, grad_log_prob = sac_policy_loss_grads(smaller, len(passes), self.alpha)
        grad_q = torch.cat([sac_q_loss_grad(q_data, target), grad_q_policy], dim=-1)  # [K, 2B]
        grad_action = sum(
            member.backward_by_hand(inputs, g.unsqueeze(-1), weight_rows=n, input_grad=True)[n:, d:]
            for member, (_, inputs), g in zip(self.critic.members, passes, grad_q)
        )
        grad_mean, grad_log_std = tanh_gaussian_backward(grad_action, grad_log_prob, action, log_std, eps)
        logged = {"q_loss": q_loss, "policy_loss": policy_loss, "q": q_pi.mean()}
        if policy_penalty is not None:
            with torch.enable_grad():
                leaves = mean.clone().requires_grad_(), log_std.clone().requires_grad_()
                penalty = policy_penalty(*leaves)
                penalty_mean, penalty_log_std = torch.autograd.grad(penalty_weight * penalty, leaves)
            grad_mean, grad_log_std = grad_mean + penalty_mean, grad_log_std + penalty_log_std
            logged["policy_loss"] = policy_loss + penalty_weight * penalty.detach()
            logged["penalty"] = penalty.detach()
        grad_out = split_mean_log_std_backward(grad_mean, grad_log_std, out[:n], c.log_std_min, c.log_std_max)
        self.actor.backward_by_hand(actor_inputs, grad_out)
        return logged

    def tensors(self) -> dict[str, Tensor]:
        """All weights, target and optimiser state, for a checkpoint."""
        return module_tensors(
            {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}, self.optimizer
        )

    def load_tensors(self, tensors: dict[str, Tensor]) -> None:
        """Inverse of tensors()."""
        load_module_tensors(
            {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}, self.optimizer, tensors
        )

    def describe(self) -> dict[str, Any]:
        """Shapes needed to rebuild the networks from a checkpoint."""
        return {"obs_dim": self.obs_dim, "action_dim": self.action_dim}
