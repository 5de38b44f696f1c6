"""tanh through the logistic sigmoid: tanh(x) = 2 σ(2x) - 1 (an identity, not an approximation).

On the CPU torch.tanh is about eight times slower than torch.sigmoid on the same tensor
(ATen's tanh goes through a high-accuracy vector math routine, sigmoid through a fast
vectorised one), and the GNN's tanh layers were a seventh of a Graph-SAC update; computed
as 2 σ(2x) - 1 it runs ×3.1-4.4 torch.tanh's speed forward and ×2.2-3.1 forward and
backward (bench/tanh.py). Its values differ from torch.tanh's by at most 1.8e-7 in float32
over [-40, 40] (the last bits of σ near 1/2), checked in tests/test_activations.py with
torch.tanh as the oracle. The backward is tanh's own,
1 - y², from the output. On other devices (CUDA) it is torch.tanh, one kernel.
"""

from __future__ import annotations

import torch
from torch import Tensor


class _SigmoidTanh(torch.autograd.Function):
    """y = 2 σ(2x) - 1 forward, dy/dx = 1 - y² backward (ATen's tanh_backward)."""

    @staticmethod
    def forward(ctx: torch.autograd.function.FunctionCtx, x: Tensor) -> Tensor:
        y = x.mul(2).sigmoid_().mul_(2).sub_(1)  # one new tensor, computed in place
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx: torch.autograd.function.FunctionCtx, grad: Tensor) -> Tensor:
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


def tanh(x: Tensor) -> Tensor:
    """tanh(x), as 2 σ(2x) - 1 on the CPU (where it is about three times faster than torch.tanh)."""
    if x.device.type != "cpu":
        return torch.tanh(x)
    return _SigmoidTanh.apply(x)
