"""MLP SAC learns: on a small control task it clearly beats random actions."""

from __future__ import annotations


import pytest
import torch

from sgmorph.config import SACConfig
from sgmorph.rl.replay import ReplayBuffer
from sgmorph.rl.sac import Specialist


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class Reach:
    """Move a point in the plane to the origin: x' = clip(x + 0.25 a), reward -|x'|, 20 steps, 16 copies at once."""

    steps = 20

    def __init__(self, seed: int) -> None:
        self.g = torch.Generator().manual_seed(seed)

    def reset(self, n: int = 16) -> torch.Tensor:
        return torch.rand(n, 2, generator=self.g) * 4 - 2

    @staticmethod
    def step(x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        nxt = (x + 0.25 * a).clamp(-2, 2)
        return nxt, -nxt.norm(dim=-1)


def mean_return(env: Reach, act) -> float:
    x, total = env.reset(64), torch.zeros(64)
    for _ in range(env.steps):
        x, r = env.step(x, act(x))
        total += r
    return float(total.mean())


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_sac_beats_random_actions_on_a_small_control_task(precision: str) -> None:
    torch.manual_seed(0)
    env = Reach(seed=0)
    sac = Specialist(2, 2, SACConfig(hidden=(64, 64), batch_size=128, gamma=0.9, precision=precision))
    buffer = ReplayBuffer(2, 2, 100_000)
    losses = []
    for _ in range(30):  # episodes of 16 parallel copies, 25 updates after each
        x = env.reset()
        for _ in range(env.steps):
            a = sac.act(x)
            nxt, r = env.step(x, a)
            buffer.add(x, a, r, nxt, torch.zeros(len(r)))
            x = nxt
        losses += [sac.update(buffer.sample(128))["q_loss"] for _ in range(25)]
    random_return = mean_return(Reach(1), lambda x: torch.rand(x.shape[0], 2) * 2 - 1)
    sac_return = mean_return(Reach(1), lambda x: sac.act(x, deterministic=True))
    # random is about -27, the best possible about -8: demand most of the gap
    assert sac_return > random_return + 0.6 * (0.0 - random_return) - 5.0
    assert sac_return > -14.0


def test_one_stacked_critic_pass_gives_the_gradients_of_separate_losses() -> None:
    torch.manual_seed(0)
    sac = Specialist(5, 2, SACConfig(hidden=(16, 16)))
    obs, a, target = torch.randn(8, 5), torch.rand(8, 2), torch.randn(8)
    params = [*sac.actor.parameters(), *sac.critic.parameters()]

    def losses(stacked: bool) -> list[torch.Tensor]:
        torch.manual_seed(1)
        from sgmorph.nn.heads import sample_tanh_gaussian
        from sgmorph.rl.sac import sac_policy_loss, sac_q_loss

        action, log_prob = sample_tanh_gaussian(*sac.policy(obs))
        if stacked:
            rows = torch.cat([torch.cat([obs, a], -1), torch.cat([obs, action], -1)])
            q_data, q_pol = sac.critic(rows, weight_grad="first_half").squeeze(-1).chunk(2, dim=-1)
        else:
            q_data = sac.critic(torch.cat([obs, a], -1)).squeeze(-1)
            q_pol = sac.critic(torch.cat([obs, action], -1), weight_grad="none").squeeze(-1)
        total = sac_q_loss(q_data, target) + sac_policy_loss(q_pol.min(0).values, log_prob.sum(-1), 0.01)
        return list(torch.autograd.grad(total, params))

    for g_stacked, g_separate in zip(losses(True), losses(False)):
        torch.testing.assert_close(g_stacked, g_separate)
