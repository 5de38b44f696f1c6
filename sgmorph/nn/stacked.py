"""K linear layers of one shape as one module with stacked weights: one batched product
(`torch.baddbmm`) per layer instead of K small ones. The twin critics of Graph-SAC are built
from it (sgmorph.nn.gnn.GraphQ), so both twins share one pass of gathers and scatters.

A stacked weight [K, out, in] is the stack of the K nn.Linear weights [out, in] it replaces
(bias [K, out]), so a checkpoint of K separate networks loads by stacking (`stack_members`).

A layer of one output (the critics' Q heads) has its backward written out (`_OneOutput`):
autograd's gradient of the transposed weight is the product xᵀ g [K, in, rows] x [K, rows, 1],
which the CPU computes at about 2 GFLOP/s (1.1 ms of every Graph-SAC update for 0.003 GFLOP);
the same gradient as gᵀ x [K, 1, rows] x [K, rows, in], in the weight's own layout as
nn.Linear's backward computes it, takes 0.05 ms. Values are the same to the bit, gradients to
float32 rounding (the same sums in another order). The input's gradient g W, an outer product
of [K, rows, 1] and [K, 1, in], is computed as that broadcast product (the same values to the bit,
about four times bmm's speed on the 2-core AMD host of docs/benchmarks.md).

On an AMD processor with AVX-512 the float32 layers (stacked or not, `Linear`) compute their
products with oneDNN instead of MKL, which runs no AVX-512 kernels there (sgmorph.nn.onednn).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from sgmorph.nn.onednn import OneDNNLinear, uses_onednn


class StackedLinear(nn.Module):
    """K independent y_k = x_k W_kᵀ + b_k: [K, rows, in] -> [K, rows, out]; a shared input
    [rows, in] is the same rows for every k."""

    def __init__(self, k: int, in_features: int, out_features: int, bias: bool = True) -> None:
        super().__init__()
        self.k, self.in_features, self.out_features = k, in_features, out_features
        self.weight = nn.Parameter(torch.empty(k, out_features, in_features))
        self.bias = nn.Parameter(torch.empty(k, out_features)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """nn.Linear's initialisation, member by member."""
        bound = 1.0 / math.sqrt(self.in_features)
        for k in range(self.k):
            nn.init.kaiming_uniform_(self.weight[k], a=math.sqrt(5))
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        if self.out_features > 1 and uses_onednn(x, self.weight):
            return OneDNNLinear.apply(x, self.weight, self.bias)  # a shared x stays [rows, in]
        if x.dim() == 2:  # shared input: the same rows for every k (a view, no copy)
            x = x.expand(self.k, *x.shape)
        if self.out_features == 1 and self.bias is not None and not torch.is_autocast_enabled(x.device.type):
            return _OneOutput.apply(x, self.weight, self.bias)  # the last layers, always in float32
        w = self.weight.transpose(1, 2)
        return torch.bmm(x, w) if self.bias is None else torch.baddbmm(self.bias.unsqueeze(1), x, w)


class _OneOutput(torch.autograd.Function):
    """y = x Wᵀ + b for K layers of one output: x [K, rows, in], W [K, 1, in], b [K, 1] -> [K, rows, 1].
    The backward is autograd's, each gradient computed in its tensor's own layout (module docstring)."""

    @staticmethod
    def forward(ctx: torch.autograd.function.FunctionCtx, x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
        ctx.save_for_backward(x, weight)
        return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))

    @staticmethod
    def backward(ctx: torch.autograd.function.FunctionCtx, grad: Tensor) -> tuple[Tensor | None, ...]:
        x, weight = ctx.saved_tensors
        needs_x, needs_weight, needs_bias = ctx.needs_input_grad
        return (grad * weight if needs_x else None,  # dL/dx = g W, an outer product
                torch.bmm(grad.transpose(1, 2), x) if needs_weight else None,  # dL/dW = gᵀ x
                grad.sum(1) if needs_bias else None)


class Linear(nn.Linear):
    """nn.Linear whose float32 products go through oneDNN where sgmorph.nn.onednn says so
    (the same parameters and state dict)."""

    def forward(self, x: Tensor) -> Tensor:
        if uses_onednn(x, self.weight):
            return OneDNNLinear.apply(x, self.weight, self.bias)
        return super().forward(x)


def linear(in_features: int, out_features: int, bias: bool = True, k: int | None = None) -> nn.Module:
    """One layer (Linear), or K of them stacked (StackedLinear) when k is given."""
    return Linear(in_features, out_features, bias) if k is None else StackedLinear(k, in_features, out_features, bias)


def stack_members(state: dict[str, Tensor], members: list[str], stacked: str) -> None:
    """Rewrite, in place, the keys `{member}{name}` of K separate layers' state dict (one
    prefix per member, in order) as the stacked keys `{stacked}{name}`: the K tensors stacked."""
    first = members[0]
    for key in [k for k in state if k.startswith(first)]:
        name = key[len(first):]
        state[stacked + name] = torch.stack([state.pop(member + name) for member in members])
