"""The critics' one-output last layer (sgmorph.nn.stacked, `_OneOutput`: its backward written
out) against autograd through the plain batched product, forward and backward, at the
Graph-SAC update's shape: the stacked twins' [2, 2560, 256] hidden rows (640 transitions of 5
graphs) -> [2, 2560, 1], in turn in one process; gradients agree to 1e-5 (asserted).

    python -m bench.one_output [--runs 7] [--calls 200] [--threads 2]
"""

from __future__ import annotations

from typing import Callable

import torch

from bench.args import arguments
from bench.op_rates import Parts, part_rates, report
from sgmorph.nn.stacked import StackedLinear

K, ROWS, FEATURES = 2, 2560, 256


def plain(layer: StackedLinear, x: torch.Tensor) -> torch.Tensor:
    """The oracle: autograd's backward of baddbmm with the transposed weight."""
    return torch.baddbmm(layer.bias.unsqueeze(1), x, layer.weight.transpose(1, 2))


def main() -> None:
    args = arguments(__doc__, runs=7, calls=200, threads=2)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    layer = StackedLinear(K, FEATURES, 1)
    x = torch.randn(K, ROWS, FEATURES).requires_grad_()
    grad = torch.randn(K, ROWS, 1)
    params = (x, layer.weight, layer.bias)
    ours = torch.autograd.grad(layer(x), params, grad)
    want = torch.autograd.grad(plain(layer, x), params, grad)
    for a, b in zip(ours, want):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-5), f"gradients differ by {float((a - b).abs().max())}"

    def parts(fn: Callable[[torch.Tensor], torch.Tensor]) -> Parts:
        return {"forward": lambda: fn(x.detach()),
                "forward_backward": lambda: torch.autograd.grad(fn(x), params, grad)}

    rates = part_rates({"autograd": parts(lambda v: plain(layer, v)), "sgmorph": parts(layer)}, args.runs, args.calls)
    print(report(rates, "autograd", "sgmorph", "ratio_to_autograd", args.threads))


if __name__ == "__main__":
    main()
