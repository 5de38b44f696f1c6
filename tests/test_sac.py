"""MLP SAC learns: on a small control task it clearly beats random actions; one update gives
the critic the gradients of the critic loss alone and the actor those of the policy loss alone."""

from __future__ import annotations


import pytest
import torch

from sgmorph.config import SACConfig
from sgmorph.nn.heads import gaussian_kl
from sgmorph.rl.replay import Batch, ReplayBuffer
from sgmorph.nn.heads import sample_tanh_gaussian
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


def _twin_specialists(config: SACConfig, obs_dim: int = 7, action_dim: int = 3) -> tuple[Specialist, Specialist]:
    torch.manual_seed(0)
    first, second = Specialist(obs_dim, action_dim, config), Specialist(obs_dim, action_dim, config)
    second.load_tensors(first.tensors())
    return first, second


def _batch(obs_dim: int = 7, action_dim: int = 3, n: int = 32) -> Batch:
    g = torch.Generator().manual_seed(3)
    return Batch(torch.randn(n, obs_dim, generator=g), torch.rand(n, action_dim, generator=g) * 2 - 1,
                 torch.randn(n, generator=g), torch.randn(n, obs_dim, generator=g), (torch.rand(n, generator=g) < 0.2).float())


def _kl_to_fixed(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    return gaussian_kl(mean, log_std, torch.full_like(mean, 0.3), torch.full_like(log_std, -0.5)).sum(-1).mean()


@pytest.mark.parametrize("penalty", [None, _kl_to_fixed])
def test_update_gives_each_network_the_gradient_of_its_own_loss(penalty) -> None:
    """The oracle takes each loss's gradient separately (critic loss -> critic, policy loss ->
    actor through the critic's input), with the same noise; the update's single backward must match."""
    sac, oracle = _twin_specialists(SACConfig(hidden=(32, 32), precision="float32"))
    batch, c = _batch(), oracle.config
    torch.manual_seed(7)
    logged = sac.update(batch, penalty, 0.5)
    torch.manual_seed(7)  # the equations written out, not the module's loss functions
    with torch.no_grad():
        a_next, logp_next = sample_tanh_gaussian(*oracle.policy(batch.next_obs))
        q1_next, q2_next = oracle.q(batch.next_obs, a_next, target=True)
        soft_value = torch.minimum(q1_next, q2_next) - oracle.alpha * logp_next.sum(-1)
        y = batch.reward + c.gamma * (1 - batch.terminated) * soft_value
    q1, q2 = oracle.q(batch.obs, batch.action)
    q_loss = 0.5 * ((q1 - y) ** 2).mean() + 0.5 * ((q2 - y) ** 2).mean()
    mean, log_std = oracle.policy(batch.obs)
    action, log_prob = sample_tanh_gaussian(mean, log_std)
    q1_pi, q2_pi = oracle.q(batch.obs, action)
    policy_loss = (oracle.alpha * log_prob.sum(-1) - torch.minimum(q1_pi, q2_pi)).mean()
    if penalty is not None:
        policy_loss = policy_loss + 0.5 * penalty(mean, log_std)
    critic_grads = torch.autograd.grad(q_loss, list(oracle.critic.parameters()))
    actor_grads = torch.autograd.grad(policy_loss, list(oracle.actor.parameters()))
    assert logged["q_loss"] == pytest.approx(q_loss.item(), rel=1e-5)
    assert logged["policy_loss"] == pytest.approx(policy_loss.item(), rel=1e-5)
    for p, g in [*zip(sac.critic.parameters(), critic_grads), *zip(sac.actor.parameters(), actor_grads)]:
        assert g.abs().sum() > 0
        torch.testing.assert_close(p.grad, g, rtol=1e-4, atol=1e-6)
    assert all(p.requires_grad for p in sac.critic.parameters())  # unfrozen again after the policy loss
