"""MLP SAC update speed (batch 256, hidden (200, 200, 200)): sgmorph's Specialist (float32,
bfloat16, and float32 through autograd's backward instead of the hand-written one; the JSON
says which precision `auto` picks on this CPU) against a plain CleanRL-style
PyTorch SAC, measured in the same run, in turn.

    python -m bench.sac_update [--runs 5] [--updates 200] [--threads 2] [--dof 6]
"""

from __future__ import annotations

import argparse
from functools import partial
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from bench.update_rates import compare, plain_polyak
from sgmorph.config import SACConfig
from sgmorph.rl.replay import ReplayBuffer
from sgmorph.rl.sac import Specialist


class PlainActor(nn.Module):
    """CleanRL's actor: trunk, mean and log-std heads, Normal + tanh with the 1e-6 log correction."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 200) -> None:
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                   nn.Linear(hidden, hidden), nn.ReLU())
        self.mean, self.log_std = nn.Linear(hidden, act_dim), nn.Linear(hidden, act_dim)

    def get_action(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(x)
        normal = torch.distributions.Normal(self.mean(h), self.log_std(h).clamp(-20, 2).exp())
        u = normal.rsample()
        a = torch.tanh(u)
        return a, (normal.log_prob(u) - torch.log(1 - a.pow(2) + 1e-6)).sum(1)


def plain_q(in_dim: int, hidden: int = 200) -> nn.Module:
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))


def plain_sac(obs_dim: int, act_dim: int, buffer: ReplayBuffer, batch: int) -> Callable[[], None]:
    """A straightforward SAC update: critic step, then actor step, then a Polyak loop."""
    actor = PlainActor(obs_dim, act_dim)
    q1, q2, q1t, q2t = (plain_q(obs_dim + act_dim) for _ in range(4))
    q1t.load_state_dict(q1.state_dict())
    q2t.load_state_dict(q2.state_dict())
    q_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=1e-3)
    a_opt = torch.optim.Adam(actor.parameters(), lr=1e-3)
    alpha, gamma, tau = 0.01 / act_dim, 0.975, 0.01

    def update() -> None:
        b = buffer.sample(batch)
        with torch.no_grad():
            na, nlp = actor.get_action(b.next_obs)
            x = torch.cat([b.next_obs, na], 1)
            y = b.reward + (1 - b.terminated) * gamma * (torch.min(q1t(x), q2t(x)).view(-1) - alpha * nlp)
        x = torch.cat([b.obs, b.action], 1)
        q_loss = F.mse_loss(q1(x).view(-1), y) + F.mse_loss(q2(x).view(-1), y)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        a, lp = actor.get_action(b.obs)
        x = torch.cat([b.obs, a], 1)
        pi_loss = (alpha * lp - torch.min(q1(x), q2(x)).view(-1)).mean()
        a_opt.zero_grad()
        pi_loss.backward()
        a_opt.step()
        plain_polyak([*q1.parameters(), *q2.parameters()], [*q1t.parameters(), *q2t.parameters()], tau)

    return update


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dof", type=int, default=6)
    args = parser.parse_args()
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
    autograd = Specialist(obs_dim, act_dim, SACConfig(precision="float32"))
    variants["sgmorph float32 autograd"] = lambda: autograd.update(buffer.sample(256), by_hand=False)
    compare(variants, args.runs, args.updates, args.threads, warmup=20,
            float32=["sgmorph float32", "sgmorph float32 autograd"])


if __name__ == "__main__":
    main()
