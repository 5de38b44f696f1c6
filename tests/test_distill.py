"""After distillation the MLP's mean actions and Q values match the GNN's on held-out states."""

from __future__ import annotations


import pytest
import torch

from sgmorph.config import LearningConfig
from sgmorph.morphology import load_family
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.rl.distill import ImaginedStates, distill, gnn_targets
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import flat_obs


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def states(n: int, m: int, seed: int) -> ImaginedStates:
    g = torch.Generator().manual_seed(seed)
    return ImaginedStates(torch.randn(m, 5, generator=g), torch.randn(m, n, 2, generator=g), torch.rand(m, n, generator=g) * 2 - 1)


def test_distilled_mlp_matches_the_gnn_on_held_out_states() -> None:
    torch.manual_seed(0)
    morph = load_family("crawler").morphology("cr4")
    config = LearningConfig.from_dict(
        {
            "graph_sac": {"hidden_state": 16, "message_size": 16, "rounds": 3, "output_hidden": [64, 64]},
            "sac": {"hidden": [128, 128]},
            "distill": {"iterations": 2000, "actor_lr": 2e-3, "critic_lr": 2e-3, "batch_size": 256},
        }
    )
    gen = Generalist(2, config.graph_sac)
    with torch.no_grad():  # make the GNN's outputs vary clearly from state to state
        for layer in (gen.actor.output.layers[-1], gen.critic.output.layers[-1]):
            layer.weight.mul_(8.0)
    design = morph.design_space.sample(seed=1)
    specialist, metrics = distill(gen, morph, design, states(4, 6000, seed=0), config)

    held_out = states(4, 500, seed=99)
    target = gnn_targets(gen, morph, design, held_out, 0.5, 4096, precision="float32")
    with torch.no_grad():
        mean, log_std = specialist.policy(target.obs)
        q = specialist.q(target.obs, target.action).mean(0)
    untrained_gap = (torch.tanh(target.mean) - 0).abs().mean()
    action_gap = (torch.tanh(mean) - torch.tanh(target.mean)).abs().mean()
    assert untrained_gap > 0.1 and action_gap < 0.3 * untrained_gap
    assert (log_std - target.log_std).abs().mean() < 0.2
    q_spread = target.q.std()
    assert (q - target.q).abs().mean() < 0.25 * q_spread
    assert metrics["kl"] < 0.5

    # the targets are the GNN's node-averaged Q for this design
    feats = design_features(morph.design_space, design[None])[0]
    batch = GraphBatch.from_morphology(morph, held_out.obs_global, held_out.obs_nodes, feats)
    with torch.no_grad():
        torch.testing.assert_close(gen.q(batch, target.action.reshape(-1)), target.q)
    torch.testing.assert_close(target.obs, flat_obs(held_out.obs_global, held_out.obs_nodes))
