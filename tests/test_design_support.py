"""A generalist whose Q is a known function of the design, and a small real store."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from sgmorph.morphology import Morphology
from sgmorph.nn.graph_batch import GraphBatch


class KnownQ(nn.Module):
    """Same interface as the Generalist (policy(batch), critic(batch, action)) with known values.

    Policy mean of node i = its first design feature f_i, so the mean action is tanh(f_i).
    Twin head 1: Q_i = -(a_i - tanh(u*_i))^2 - s^g_0; head 2 adds `spread` * |s^g_0|.
    The objective is therefore maximal at f = u* (normalised design), where it equals
    -mean(s^g_0) (head 1 is the min of the twins), and the twin disagreement is spread * mean |s^g_0|.
    """

    def __init__(self, optimum_unit: np.ndarray, params_per_node: int = 1, spread: float = 0.1) -> None:
        super().__init__()
        self.target = torch.tanh(torch.as_tensor(optimum_unit, dtype=torch.float32))
        self.params_per_node = params_per_node
        self.spread = spread

    def _node_index(self, batch: GraphBatch) -> Tensor:
        (m, n), = batch.structure.groups
        return torch.arange(m * n) % n

    def policy(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        first_feature = batch.x[:, -self.params_per_node]
        return first_feature, torch.zeros_like(first_feature)

    def critic(self, batch: GraphBatch, action: Tensor) -> Tensor:
        s0 = batch.x[:, 0]
        q1 = -(action - self.target[self._node_index(batch)]).square() - s0
        return torch.stack([q1, q1 + self.spread * s0.abs()])


def start_states(morphology: Morphology, count: int, seed: int = 0) -> tuple[Tensor, Tensor]:
    """Random start states (global [count, 5], nodes [count, N, 2])."""
    g = torch.Generator().manual_seed(seed)
    return torch.randn(count, 5, generator=g), torch.randn(count, morphology.dof, 2, generator=g)
