"""Multi-layer perceptrons: the specialist's actor and critic, and the GNNs' output nets.

(K MLPs alone as one batched `baddbmm` per layer measured within 15 % of K separate
`addmm`s forward+backward on this CPU, so the specialist's twins are a plain list; the GNN
critics' output nets are stacked (k) because the message passing before them is.)
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from sgmorph.nn.precision import full_precision
from sgmorph.nn.stacked import linear


class MLP(nn.Module):
    """in -> hidden... (ReLU) -> out; K of them with stacked weights when k is given (rows
    [K, B, in], or [B, in] shared by the K, -> [K, B, out]).

    Under `sgmorph.nn.precision.matmul_precision("bfloat16")` the hidden layers multiply in
    bfloat16; the last layer always computes in float32 (outputs are Q values and action
    parameters, which bfloat16's 3 significant digits would blur).
    """

    def __init__(self, in_features: int, hidden: tuple[int, ...], out_features: int, k: int | None = None) -> None:
        super().__init__()
        sizes = (in_features, *hidden, out_features)
        self.layers = nn.ModuleList(linear(a, b, k=k) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: Tensor) -> Tensor:
        """Evaluate the network on rows x [B, in]."""
        for layer in self.layers[:-1]:
            x = layer(x).relu_()  # in place: a layer's backward does not need its output
        last = self.layers[-1]
        with full_precision(x.device.type):
            return last(x.to(last.weight.dtype))


class TwinMLP(nn.Module):
    """K independent MLPs of one layout (the twin Q networks of SAC); outputs stacked [K, ...]."""

    def __init__(self, in_features: int, hidden: tuple[int, ...], out_features: int, k: int = 2) -> None:
        super().__init__()
        self.members = nn.ModuleList(MLP(in_features, hidden, out_features) for _ in range(k))

    def forward(self, x: Tensor) -> Tensor:
        """[B, in] -> [K, B, out]."""
        return torch.stack([m(x) for m in self.members])
