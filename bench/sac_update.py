"""MLP SAC update speed (batch 256, hidden (200, 200, 200)): sgmorph's Specialist in float32 and
in bfloat16 (the JSON says which precision `auto` picks on this CPU) against a plain PyTorch SAC
written with care, measured in the same run, interleaved update by update
(bench.update_rates.interleaved_rates), batch sampling included.

The reference is CleanRL's `sac_continuous_action.py` update written the way a careful engineer
would: one Adam per network (actor, twin critic; torch's fused kernel), a critic step, then an
actor step with the critics frozen (requires_grad_(False), so no weight gradients are computed
for them), and one foreach Polyak update of the targets.

    python -m bench.sac_update [--runs 5] [--updates 200] [--threads 2] [--dof 6]
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from bench.args import arguments
from bench.update_rates import compare, plain_adam, plain_steps, plain_tanh_gaussian
from sgmorph.config import SACConfig
from sgmorph.rl.replay import ReplayBuffer
from sgmorph.rl.sac import Specialist


def mlp(in_dim: int, out_dim: int, hidden: int = 200) -> nn.Sequential:
    """Three ReLU layers of `hidden` units and a linear output layer."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))


class PlainActor(nn.Module):
    """Tanh-Gaussian actor: one MLP whose output holds the mean and the log-std of each joint."""

    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 2 * act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, log π summed over joints) of a reparameterised sample."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        a, log_prob = plain_tanh_gaussian(mean, log_std.clamp(-20, 2))
        return a, log_prob.sum(-1)


class PlainTwinQ(nn.Module):
    """Two independent Q networks on [s, a]."""

    def __init__(self, in_dim: int) -> None:
        super().__init__()
        self.q1, self.q2 = mlp(in_dim, 1), mlp(in_dim, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, action], -1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


def plain_sac(obs_dim: int, act_dim: int, buffer: ReplayBuffer, batch: int) -> Callable[[], None]:
    """One SAC update: critic step, actor step through the frozen critics, foreach Polyak."""
    actor, critic, target = PlainActor(obs_dim, act_dim), PlainTwinQ(obs_dim + act_dim), PlainTwinQ(obs_dim + act_dim)
    target.load_state_dict(critic.state_dict())
    target.requires_grad_(False)
    critic_params, target_params = list(critic.parameters()), list(target.parameters())
    q_opt, a_opt = plain_adam(critic_params, 1e-3), plain_adam(actor.parameters(), 1e-3)
    alpha, gamma, tau = 0.01 / act_dim, 0.975, 0.01

    def update() -> None:
        b = buffer.sample(batch)
        with torch.no_grad():
            next_action, next_log_prob = actor(b.next_obs)
            y = b.reward + (1 - b.terminated) * gamma * (torch.min(*target(b.next_obs, next_action)) - alpha * next_log_prob)
        q1, q2 = critic(b.obs, b.action)
        q_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)

        def actor_loss() -> torch.Tensor:
            action, log_prob = actor(b.obs)
            return (alpha * log_prob - torch.min(*critic(b.obs, action))).mean()

        plain_steps(critic, q_loss, q_opt, actor_loss, a_opt, target_params, critic_params, tau)

    return update


def main() -> None:
    args = arguments(__doc__, runs=5, updates=200, threads=2, dof=6)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    obs_dim, act_dim = 5 + 2 * args.dof, args.dof
    buffer = ReplayBuffer(obs_dim, act_dim, 100_000)
    m = 60_000
    buffer.add(torch.randn(m, obs_dim), torch.rand(m, act_dim) * 2 - 1, torch.randn(m), torch.randn(m, obs_dim), torch.zeros(m))
    variants: dict[str, Callable[[], object]] = {"plain": plain_sac(obs_dim, act_dim, buffer, 256)}
    for precision in ("float32", "bfloat16"):
        specialist = Specialist(obs_dim, act_dim, SACConfig(precision=precision))
        variants[f"sgmorph {precision}"] = partial(lambda s: s.update(buffer.sample(256)), specialist)
    compare(variants, args.runs, args.updates, args.threads, warmup=20, float32=["sgmorph float32"])


if __name__ == "__main__":
    main()
