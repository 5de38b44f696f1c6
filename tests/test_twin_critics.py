"""The twin critics in one pass with stacked weights equal two separate networks (values and
gradients, float32), and a checkpoint whose twins were two separate networks still loads,
weights and Adam state, and resumes training."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from sgmorph.config import LearningConfig
from sgmorph.morphology import load_family
from sgmorph.nn.checkpoint import save_checkpoint
from sgmorph.nn.gnn import GNNShape, GraphQ, MessagePassing
from sgmorph.nn.graph_batch import GraphBatch, GraphGroup, design_features
from sgmorph.nn.mlp import MLP
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import load_generalist
from sgmorph.rl.replay import GraphTransitions
from sgmorph.rl.updates import make_adam, module_tensors

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SHAPE = GNNShape(hidden_state=16, message_size=8, rounds=3, output_hidden=(32, 24))
CONFIG = {"graph_sac": {"hidden_state": 16, "message_size": 8, "rounds": 3, "output_hidden": [32, 24]}}
F_IN = 5 + 2 + 1  # halfcheetah: one design value per node


class SeparateTwins(nn.Module):
    """The twin critics as they were before their weights were stacked: two networks, each
    its own message passing and output net (state-dict keys gnns.{k}.… and outputs.{k}.…)."""

    def __init__(self, in_features: int, shape: GNNShape) -> None:
        super().__init__()
        self.gnns = nn.ModuleList(
            MessagePassing(in_features + 1, shape.hidden_state, shape.message_size, shape.rounds) for _ in range(2))
        self.outputs = nn.ModuleList(MLP(shape.hidden_state, shape.output_hidden, 1) for _ in range(2))

    def forward(self, batch: GraphBatch, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([batch.x, action.unsqueeze(-1)], dim=-1)
        return torch.stack([out(gnn(x, batch)).squeeze(-1) for gnn, out in zip(self.gnns, self.outputs)])


def mixed_batch(seed: int = 0) -> tuple[GraphBatch, torch.Tensor]:
    """Transitions of three halfcheetah graphs (2, 3 and 6 nodes) in one batch, and per-node actions."""
    g = torch.Generator().manual_seed(seed)
    family, groups = load_family("halfcheetah"), []
    for k, mid in enumerate(("hc2", "hc3b", "hc6")):
        morph = family.morphology(mid)
        feats = design_features(morph.design_space, morph.design_space.sample(seed=k))
        groups.append(GraphGroup(morph.graph, torch.randn(7, 5, generator=g), torch.randn(7, morph.dof, 2, generator=g),
                                 feats))
    batch = GraphBatch.from_groups(groups)
    return batch, torch.rand(batch.x.shape[0], generator=g) * 2 - 1


def test_the_stacked_twins_equal_two_separate_networks_values_and_gradients() -> None:
    torch.manual_seed(0)
    separate = SeparateTwins(F_IN, SHAPE)
    fused = GraphQ(F_IN, SHAPE)
    fused.load_state_dict(separate.state_dict())  # the old layout's keys, stacked on the way in
    batch, action = mixed_batch()
    action.requires_grad_(True)
    q_separate, q_fused = separate(batch, action), fused(batch, action)
    assert q_fused.shape == (2, batch.x.shape[0])
    torch.testing.assert_close(q_fused, q_separate, rtol=0, atol=1e-6)
    weights = torch.linspace(-1, 1, batch.x.shape[0])
    g_separate = torch.autograd.grad((q_separate * weights).sum(), [action, *separate.parameters()])
    g_fused = torch.autograd.grad((q_fused * weights).sum(), [action, *fused.parameters()])
    torch.testing.assert_close(g_fused[0], g_separate[0], rtol=0, atol=1e-6)  # to the actions (the policy loss)
    by_name = dict(zip([n for n, _ in separate.named_parameters()], g_separate[1:]))
    for (name, _), grad in zip(fused.named_parameters(), g_fused[1:]):
        module, rest = name.split(".", 1)
        old = {"gnn": "gnns", "output": "outputs"}[module]
        expected = torch.stack([by_name[f"{old}.{k}.{rest}"] for k in range(2)])
        torch.testing.assert_close(grad, expected, rtol=0, atol=1e-6)


def old_checkpoint(folder: Path) -> tuple[SeparateTwins, SeparateTwins, torch.optim.Adam]:
    """A generalist checkpoint in the layout of separate twins, after 3 Adam steps: written
    from the old networks' own state-dict names and their own Adam, parameter by parameter.
    Returns the old critic, its target and their Adam."""
    torch.manual_seed(0)
    config = LearningConfig.from_dict(CONFIG)
    gen = Generalist(1, config.graph_sac)
    critic, target = SeparateTwins(F_IN, SHAPE), SeparateTwins(F_IN, SHAPE)
    target.load_state_dict(critic.state_dict())
    adam = make_adam([(gen.actor.parameters(), 1e-3), (critic.parameters(), 1e-3)])
    batch, action = mixed_batch(1)
    for _ in range(3):
        adam.zero_grad()
        mean, _ = gen.actor(batch)
        (critic(batch, action).square().mean() + mean.square().mean()).backward()
        adam.step()
    tensors = module_tensors({"actor": gen.actor, "critic": critic, "critic_target": target}, adam)
    assert "critic.gnns.1.message.edge.weight" in tensors and "critic.gnn.message.edge.weight" not in tensors
    meta = {"kind": "generalist", "model_id": "old", "config": config.to_dict(),
            "shapes": {"params_per_node": 1, "input_layout": gen.describe()["input_layout"]}}
    save_checkpoint(folder, tensors, meta)
    return critic, target, adam


def test_a_checkpoint_of_separate_twins_loads_with_its_adam_state_and_resumes(tmp_path: Path) -> None:
    critic, target, adam = old_checkpoint(tmp_path / "old")
    gen, _ = load_generalist(tmp_path / "old")
    batch, action = mixed_batch(2)
    with torch.no_grad():
        torch.testing.assert_close(gen.critic(batch, action), critic(batch, action), rtol=0, atol=1e-6)
        torch.testing.assert_close(gen.critic_target(batch, action), target(batch, action), rtol=0, atol=1e-6)
    old_params = list(critic.parameters())
    names = [n for n, _ in critic.named_parameters()]
    new_params = [p for g in gen.optimizer.param_groups for p in g["params"]][len(list(gen.actor.parameters())):]
    assert len(new_params) == len(old_params) // 2
    for (name, _), p in zip(gen.critic.named_parameters(), new_params):
        module, rest = name.split(".", 1)
        old = {"gnn": "gnns", "output": "outputs"}[module]
        members = [old_params[names.index(f"{old}.{k}.{rest}")] for k in range(2)]
        for key in ("exp_avg", "exp_avg_sq"):
            expected = torch.stack([adam.state[m][key] for m in members])
            torch.testing.assert_close(gen.optimizer.state[p][key], expected, rtol=0, atol=0)
        assert float(gen.optimizer.state[p]["step"]) == 3.0
    next_batch, _ = mixed_batch(3)  # the same layout, other states
    g = torch.Generator().manual_seed(3)
    t = GraphTransitions(batch, next_batch.x, action, torch.randn(batch.num_graphs, generator=g), torch.zeros(batch.num_graphs))
    stats = gen.update(t)  # resumes: one more update runs
    assert all(torch.isfinite(v) for v in stats.values())
