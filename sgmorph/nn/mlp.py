"""Multi-layer perceptrons with an option to evaluate them without gradients to the weights.

`detach=True` lets a loss differentiate through a network to its inputs while leaving its
weights alone: the SAC policy loss uses the critic this way, so that actor and critic
losses share one backward pass.

(K networks evaluated with one batched `bmm` per layer were measured 10x slower
forward+backward than K separate `addmm`s on this CPU, so ensembles are plain lists.)
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def linear(layer: nn.Linear, x: Tensor, detach: bool = False) -> Tensor:
    """layer(x), with detach=True keeping gradients away from the layer's weights (not from x)."""
    if not detach:
        return layer(x)
    bias = None if layer.bias is None else layer.bias.detach()
    return F.linear(x, layer.weight.detach(), bias)


class MLP(nn.Module):
    """in -> hidden... (activation) -> out."""

    def __init__(
        self,
        in_features: int,
        hidden: tuple[int, ...],
        out_features: int,
        activation: Callable[[Tensor], Tensor] = torch.relu,
    ) -> None:
        super().__init__()
        sizes = (in_features, *hidden, out_features)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.activation = activation

    def forward(self, x: Tensor, detach: bool = False) -> Tensor:
        """Evaluate the network; detach=True keeps gradients away from the weights."""
        for layer in self.layers[:-1]:
            x = self.activation(linear(layer, x, detach))
        return linear(self.layers[-1], x, detach)


class TwinMLP(nn.Module):
    """K independent MLPs of one layout (the twin Q networks of SAC); outputs stacked [K, ...]."""

    def __init__(self, in_features: int, hidden: tuple[int, ...], out_features: int, k: int = 2) -> None:
        super().__init__()
        self.members = nn.ModuleList(MLP(in_features, hidden, out_features) for _ in range(k))

    def forward(self, x: Tensor, detach: bool = False) -> Tensor:
        """[..., in] -> [K, ..., out]."""
        return torch.stack([m(x, detach) for m in self.members])
