"""Graph-SAC learns on fixed data: Q loss falls, Q approaches known returns, the policy improves."""

from __future__ import annotations

import random

import pytest
import torch

from sgmorph.config import GraphSACConfig
from sgmorph.morphology import load_family
from sgmorph.nn.graph_batch import design_features
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import Bucket, GraphReplay, transitions_of



pytestmark = pytest.mark.usefixtures("one_torch_thread")


SMALL = dict(hidden_state=16, message_size=16, rounds=3, output_hidden=(64, 64), actor_lr=3e-3, critic_lr=3e-3)


def buckets(reward_fn, terminated: bool, m: int = 400, seed: int = 0) -> list[Bucket]:
    """One bucket per crawler graph; rewards from reward_fn(obs_global, obs_nodes, action)."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for morph in load_family("crawler").morphologies:
        n = morph.dof
        obs_g, obs_n = torch.randn(m, 5, generator=g), torch.randn(m, n, 2, generator=g)
        action = torch.rand(m, n, generator=g) * 2 - 1
        feats = design_features(morph.design_space, morph.design_space.sample(seed=seed))
        out.append(
            Bucket(
                key=morph.id,
                graph=morph.graph,
                design_features=feats,
                obs_global=obs_g,
                obs_nodes=obs_n,
                action=action,
                reward=reward_fn(obs_g, obs_n, action),
                next_obs_global=torch.randn(m, 5, generator=g),
                next_obs_nodes=torch.randn(m, n, 2, generator=g),
                terminated=torch.full((m,), float(terminated)),
            )
        )
    return out


def train(gen: Generalist, replay: GraphReplay, iterations: int) -> list[float]:
    rng, gen_t = random.Random(0), torch.Generator().manual_seed(0)
    return [gen.update(replay.sample(32, 5, rng=rng, generator=gen_t))["q_loss"] for _ in range(iterations)]


def evaluate_q(gen: Generalist, replay: GraphReplay) -> tuple[torch.Tensor, torch.Tensor]:
    t = transitions_of(replay.buckets, [torch.arange(len(b)) for b in replay.buckets])
    with torch.no_grad():
        return gen.q(t.batch, t.action, reduce="mean"), t.reward


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_q_loss_falls_and_q_matches_known_one_step_returns(precision: str) -> None:
    torch.manual_seed(0)

    def reward(g: torch.Tensor, nodes: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return 0.5 * g[:, 0] + nodes[:, :, 0].mean(1) - 0.5 * action.mean(1)

    replay = GraphReplay(buckets(reward, terminated=True))
    gen = Generalist(2, GraphSACConfig(**SMALL, precision=precision))
    losses = train(gen, replay, 400)
    assert sum(losses[-20:]) / 20 < 0.15 * sum(losses[:20]) / 20
    q, returns = evaluate_q(gen, replay)
    assert torch.corrcoef(torch.stack([q, returns]))[0, 1] > 0.95
    assert (q - returns).abs().mean() < 0.15


def test_q_approaches_the_discounted_return_of_a_constant_reward() -> None:
    torch.manual_seed(1)
    replay = GraphReplay(buckets(lambda g, n, a: torch.ones(g.shape[0]), terminated=False))
    gen = Generalist(2, GraphSACConfig(**SMALL, gamma=0.5, alpha=0.0, tau=0.1))
    train(gen, replay, 300)
    q, _ = evaluate_q(gen, replay)
    assert abs(float(q.mean()) - 2.0) < 0.15  # 1 / (1 - γ)


def test_policy_moves_towards_the_best_action() -> None:
    torch.manual_seed(2)

    def reward(g: torch.Tensor, nodes: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return -(action - 0.5).square().mean(1)

    replay = GraphReplay(buckets(reward, terminated=True))
    gen = Generalist(2, GraphSACConfig(**SMALL, alpha=0.001))
    t0 = replay.sample(64, 5)
    with torch.no_grad():
        before = (torch.tanh(gen.policy(t0.batch)[0]) - 0.5).abs().mean()
    train(gen, replay, 400)
    with torch.no_grad():
        after = (torch.tanh(gen.policy(t0.batch)[0]) - 0.5).abs().mean()
    assert after < 0.25 and before > 0.4
