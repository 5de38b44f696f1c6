"""MLP SAC learns: on a small control task it clearly beats random actions; its hand-written
float32 backward pass gives autograd's gradients."""

from __future__ import annotations


import pytest
import torch

from sgmorph.config import SACConfig
from sgmorph.nn.heads import gaussian_kl
from sgmorph.rl.replay import Batch, ReplayBuffer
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
def test_hand_written_backward_gives_autograds_losses_and_gradients(penalty) -> None:
    config = SACConfig(hidden=(32, 32), precision="float32", log_std_min=-0.6, log_std_max=0.6)
    by_autograd, by_hand = _twin_specialists(config)
    with torch.no_grad():  # push some log-stds past the clamp on both sides, so its mask matters
        for sac in (by_autograd, by_hand):
            sac.actor.layers[-1].weight[3:] *= 20.0
    batch = _batch()
    torch.manual_seed(7)
    expected = by_autograd.update(batch, penalty, 0.5, by_hand=False)
    torch.manual_seed(7)
    got = by_hand.update(batch, penalty, 0.5, by_hand=True)
    raw = by_autograd.actor(batch.obs)[:, 3:]  # after the step; its learning rate moves it little
    assert (raw < -0.6).any() and (raw > 0.6).any() and ((raw > -0.6) & (raw < 0.6)).any()
    assert got.keys() == expected.keys()
    for key in expected:
        torch.testing.assert_close(got[key], expected[key])
    pairs = zip(by_autograd.actor.parameters(), by_hand.actor.parameters())
    for a, b in [*pairs, *zip(by_autograd.critic.parameters(), by_hand.critic.parameters())]:
        assert b.grad is not None and b.grad.abs().sum() > 0
        torch.testing.assert_close(b.grad, a.grad, rtol=1e-4, atol=1e-6)


def test_float32_updates_follow_the_autograd_ones_over_many_steps() -> None:
    by_autograd, by_hand = _twin_specialists(SACConfig(hidden=(32, 32), precision="float32"))
    batch = _batch()
    for step in range(30):
        torch.manual_seed(step)
        by_autograd.update(batch, by_hand=False)
        torch.manual_seed(step)
        by_hand.update(batch)  # the float32 dispatch: by hand
    for a, b in zip(by_autograd.actor.parameters(), by_hand.actor.parameters()):
        torch.testing.assert_close(b, a, rtol=1e-3, atol=1e-4)
    for a, b in zip(by_autograd.critic.parameters(), by_hand.critic.parameters()):
        torch.testing.assert_close(b, a, rtol=1e-3, atol=1e-4)


def test_the_hand_written_backward_is_float32_only() -> None:
    sac = Specialist(7, 3, SACConfig(hidden=(8,), precision="bfloat16"))
    with pytest.raises(ValueError, match="float32 only"):
        sac.update(_batch(), by_hand=True)
