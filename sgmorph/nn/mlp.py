"""Multi-layer perceptrons with control over which rows give gradients to the weights.

`weight_grad="none"` lets a loss differentiate through a network to its inputs while
leaving its weights alone; `weight_grad="first_half"` evaluates two equal stacks of rows
at once, the first half with full gradients and the second half with gradients to its
inputs only. SAC uses the latter to evaluate the critic on (s, a) for the critic loss and
on (s, π(s)) for the policy loss in one pass, so both losses share one backward pass.

(K networks as one batched `baddbmm` per layer measured within 15 % of K separate
`addmm`s forward+backward on this CPU, in float32 and bfloat16, so ensembles are plain lists.)
"""

from __future__ import annotations

from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from sgmorph.nn.precision import full_precision


WeightGrad = Literal["all", "none", "first_half"]


class _FirstHalfLinear(torch.autograd.Function):
    """y = x W^T + b; the weight gradient comes from the first half of the rows only."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
        if torch.is_autocast_enabled("cpu"):
            # cast here, as autocast would, so that backward multiplies in the same precision
            dtype = torch.get_autocast_dtype("cpu")
            x, weight = x.to(dtype), weight.to(dtype)
            bias = None if bias is None else bias.to(dtype)
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        return F.linear(x, weight, bias)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, Tensor, Tensor | None]:
        x, weight = ctx.saved_tensors
        grad = grad.to(weight.dtype)
        n = x.shape[0] // 2
        grad_x = grad @ weight if ctx.needs_input_grad[0] else None
        grad_w = grad[:n].t() @ x[:n]
        grad_b = grad[:n].sum(0) if ctx.has_bias else None
        return grad_x, grad_w, grad_b


def linear(layer: nn.Linear, x: Tensor, weight_grad: WeightGrad = "all") -> Tensor:
    """layer(x) on rows [..., in]; weight_grad says which rows' gradients reach the weights."""
    if weight_grad == "all":
        return layer(x)
    if weight_grad == "first_half":
        return _FirstHalfLinear.apply(x, layer.weight, layer.bias)
    bias = None if layer.bias is None else layer.bias.detach()
    return F.linear(x, layer.weight.detach(), bias)


class MLP(nn.Module):
    """in -> hidden... (ReLU) -> out.

    Under `sgmorph.nn.precision.matmul_precision("bfloat16")` the hidden layers multiply in
    bfloat16; the last layer always computes in float32 (outputs are Q values and action
    parameters, which bfloat16's 3 significant digits would blur).

    `forward_saving_inputs` and `backward_by_hand` are the same pass without autograd, for
    the specialist's float32 update (sgmorph.rl.sac), where autograd's per-operation
    bookkeeping costs more than the products of these small layers.
    """

    def __init__(self, in_features: int, hidden: tuple[int, ...], out_features: int) -> None:
        super().__init__()
        sizes = (in_features, *hidden, out_features)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: Tensor, weight_grad: WeightGrad = "all") -> Tensor:
        """Evaluate the network on rows x [B, in] (see `linear` for weight_grad)."""
        for layer in self.layers[:-1]:
            x = torch.relu(linear(layer, x, weight_grad))
        last = self.layers[-1]
        with full_precision():
            return linear(last, x.to(last.weight.dtype), weight_grad)

    @torch.no_grad()
    def forward_saving_inputs(self, x: Tensor) -> tuple[Tensor, list[Tensor]]:
        """forward(x) in float32 without autograd; also every layer's input, for backward_by_hand."""
        inputs = []
        for i, layer in enumerate(self.layers):
            inputs.append(x)
            x = torch.addmm(layer.bias, x, layer.weight.t())
            if i < len(self.layers) - 1:
                x = x.relu_()
        return x, inputs

    @torch.no_grad()
    def backward_by_hand(
        self, inputs: list[Tensor], grad: Tensor, weight_rows: int | None = None, input_grad: bool = False
    ) -> Tensor | None:
        """Backpropagate grad = dL/d(output) [R, out] through the pass of forward_saving_inputs.

        grad may cover only the first R rows of that pass. The weight and bias gradients of
        the first `weight_rows` rows (all R by default) are written into each parameter's
        .grad (replacing it); the other rows only carry gradients towards the input. Returns
        dL/d(input) [R, in] when input_grad, else None.
        """
        rows = grad.shape[0]
        used = rows if weight_rows is None else weight_rows
        for i in reversed(range(len(self.layers))):
            layer, x = self.layers[i], inputs[i][:rows]
            torch.mm(grad[:used].t(), x[:used], out=_grad_of(layer.weight))
            torch.sum(grad[:used], 0, out=_grad_of(layer.bias))
            if i > 0:  # through the ReLU whose output is x: pass where x > 0
                grad = torch.ops.aten.threshold_backward(grad @ layer.weight, x, 0)
            elif input_grad:
                return grad @ layer.weight
        return None


def _grad_of(p: nn.Parameter) -> Tensor:
    """p.grad, allocated on first use (backward_by_hand writes into it)."""
    if p.grad is None:
        p.grad = torch.empty_like(p)
    return p.grad


class TwinMLP(nn.Module):
    """K independent MLPs of one layout (the twin Q networks of SAC); outputs stacked [K, ...]."""

    def __init__(self, in_features: int, hidden: tuple[int, ...], out_features: int, k: int = 2) -> None:
        super().__init__()
        self.members = nn.ModuleList(MLP(in_features, hidden, out_features) for _ in range(k))

    def forward(self, x: Tensor, weight_grad: WeightGrad = "all") -> Tensor:
        """[B, in] -> [K, B, out]."""
        return torch.stack([m(x, weight_grad) for m in self.members])
