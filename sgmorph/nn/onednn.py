"""Float32 linear layers through oneDNN on AMD processors with AVX-512.

torch multiplies float32 matrices on the CPU with MKL, which picks its kernels by the CPU's
vendor: on an AMD processor with AVX-512 it runs no AVX-512 kernels, at about half the rate of
oneDNN (the library torch already multiplies bfloat16 with), which does. On the 2-core AMD
host of docs/benchmarks.md a [2560, 256] x [256, 256] product took 2.0 ms with MKL and 1.1 ms
with oneDNN (`python -m bench.linear_backend`). So on such a processor the GNNs' and MLPs'
layers compute y = x Wᵀ + b and its input gradient g W
with oneDNN's linear kernel (`torch.ops.mkldnn._linear_pointwise`, the one torch.compile's CPU
backend calls); the weight gradient gᵀ x, a product over the rows that oneDNN's linear does
not run faster, stays with MKL as autograd computes it (`mm`, `bmm`). Values agree with
MKL's to float32 rounding (the same sums in another order; tests/test_onednn.py).

Elsewhere (Intel processors, AVX2-only ones, a torch without oneDNN, other devices, bfloat16
autocast) the layers are torch's own. `SGMORPH_CPU_LINEAR=onednn` or `=mkl`, set before the
first layer runs, overrides the choice (to measure both on one host).
"""

from __future__ import annotations

import os
from functools import lru_cache

import torch
from torch import Tensor

from sgmorph.errors import SgmorphError
from sgmorph.nn.precision import cpu_info

BACKEND_ENV = "SGMORPH_CPU_LINEAR"
BACKENDS = ("onednn", "mkl")

LINEAR_OP = getattr(torch.ops.mkldnn, "_linear_pointwise", None) if torch.backends.mkldnn.is_available() else None
"""oneDNN's linear kernel, a private operator (None in a torch without it); the benchmarks count
and replay it by this name."""


def onednn_by_default(vendor: str | None, flags: frozenset[str] | None) -> bool:
    """Whether oneDNN should multiply float32 on a CPU of this vendor and these flags: AMD with
    AVX-512 (where MKL runs no AVX-512 kernels); unknown CPUs keep torch's default."""
    return vendor == "AuthenticAMD" and bool(flags) and "avx512f" in flags


@lru_cache(maxsize=None)  # asked at every layer call; the process's CPU does not change
def onednn_linear_enabled() -> bool:
    """Whether float32 layers on the CPU go through oneDNN in this process (module docstring)."""
    choice = os.environ.get(BACKEND_ENV, "").strip().lower()
    if choice and choice not in BACKENDS:
        raise SgmorphError(f"{BACKEND_ENV} must be {' or '.join(BACKENDS)} (or unset), not {choice!r}")
    if choice == "mkl" or not torch.backends.mkldnn.is_available():
        return False
    if not choice and not onednn_by_default(*cpu_info()):
        return False
    try:  # a private operator: a torch without it (or with another signature) keeps its own layers
        probe = onednn_linear(torch.ones(1, 2), torch.ones(3, 2), torch.zeros(3))
    except (AttributeError, RuntimeError, TypeError):
        return False
    return probe.shape == (1, 3) and bool((probe == 2).all())


MIN_MULTIPLY_ADDS = 2**21
"""Products of fewer multiply-adds than this (rows x in x out) keep torch's: oneDNN's call costs
about 17 µs more than MKL's, which a faster kernel repays only above about this much work
(MKL was faster on [256, 64] x [64, 64] and [20, 256] x [256, 256], oneDNN on [512, 64] x
[64, 64] and [64, 256] x [256, 256]; docs/decisions.md). So the
MLPs' first and last layers, the policy's output layer and round 0's per-graph products stay
with torch."""


def uses_onednn(x: Tensor, weight: Tensor) -> bool:
    """Whether a layer with `weight` [(K,) out, in] computes on rows `x` [..., in] through oneDNN
    (float32 on the CPU, outside bfloat16 autocast, at least MIN_MULTIPLY_ADDS per product,
    where onednn_linear_enabled says so)."""
    out_features, in_features = weight.shape[-2:]
    rows = x.numel() // max(1, x.shape[-1])
    return (rows * in_features * out_features >= MIN_MULTIPLY_ADDS and x.device.type == "cpu"
            and x.dtype == torch.float32 and weight.dtype == torch.float32
            and not torch.is_autocast_enabled("cpu") and onednn_linear_enabled())


def onednn_linear(x: Tensor, weight: Tensor, bias: Tensor | None, activation: str = "none") -> Tensor:
    """x Wᵀ + b by oneDNN: x [..., in], W [out, in] (a transposed view is read as it is; a
    strided slice runs a kernel about ×40 slower). `activation` "relu" or "tanh" is applied in
    the same call (a post-op; bench.objective_fused measures what that buys)."""
    if LINEAR_OP is None:
        raise RuntimeError("this torch has no oneDNN linear kernel (torch.ops.mkldnn._linear_pointwise)")
    return LINEAR_OP(x, weight, bias, activation, [], "")


class OneDNNLinear(torch.autograd.Function):
    """y = x Wᵀ + b, forward and input gradient by oneDNN, weight gradient by MKL.

    One layer: x [..., in], W [out, in], b [out] -> [..., out]. K stacked layers
    (sgmorph.nn.stacked.StackedLinear): W [K, out, in], b [K, out], x [K, rows, in] or
    [rows, in] shared by the K -> [K, rows, out]. The gradients are autograd's: dx = g W (summed
    over the K for a shared x), dW = gᵀ x in the weight's own layout, db = Σ_rows g."""

    @staticmethod
    def forward(ctx: torch.autograd.function.FunctionCtx, x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        if weight.dim() == 2:
            return onednn_linear(x, weight, bias)
        shared = x.dim() == 2
        return torch.stack([onednn_linear(x if shared else x[k], weight[k], None if bias is None else bias[k])
                            for k in range(weight.shape[0])])

    @staticmethod
    def backward(ctx: torch.autograd.function.FunctionCtx, grad: Tensor) -> tuple[Tensor | None, ...]:
        x, weight = ctx.saved_tensors
        needs_x, needs_weight, needs_bias = ctx.needs_input_grad
        needs_bias = needs_bias and ctx.has_bias
        if weight.dim() == 2:
            rows = grad.reshape(-1, grad.shape[-1])
            dx = onednn_linear(grad, weight.t(), None) if needs_x else None
            dw = rows.t().mm(x.reshape(-1, x.shape[-1])) if needs_weight else None
            return dx, dw, rows.sum(0) if needs_bias else None
        k = weight.shape[0]
        dx = None
        if needs_x:
            parts = [onednn_linear(grad[i], weight[i].t(), None) for i in range(k)]
            dx = torch.stack(parts) if x.dim() == 3 else sum(parts[1:], parts[0])
        xs = x.expand(k, *x.shape) if x.dim() == 2 else x
        dw = torch.bmm(grad.transpose(1, 2), xs) if needs_weight else None
        return dx, dw, grad.sum(1) if needs_bias else None
