"""sgmorph.nn.activations.tanh (2 σ(2x) - 1) against torch.tanh, forward and backward, on the
Graph-SAC update's tanh layers: the stacked critics' messages [2, 3840, 64] and hidden
states [2, 2560, 64] and the actor's [2560, 64] (640 transitions of 5 graphs), in turn in
one process; the values agree to 3e-7 (asserted).

    python -m bench.tanh [--runs 7] [--calls 200] [--threads 2]
"""

from __future__ import annotations

from typing import Callable

import torch

from bench.args import arguments
from bench.op_rates import Parts, part_rates, report
from sgmorph.nn.activations import tanh

SHAPES = ((2, 3840, 64), (2, 2560, 64), (2560, 64))


def forward_backward(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, grad: torch.Tensor) -> None:
    torch.autograd.grad(fn(x), x, grad)


def main() -> None:
    args = arguments(__doc__, runs=7, calls=200, threads=2)
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    inputs = [(torch.randn(s, generator=g) * 2).requires_grad_() for s in SHAPES]
    grads = [torch.randn(s, generator=g) for s in SHAPES]
    for x in inputs:
        error = float((tanh(x.detach()) - torch.tanh(x.detach())).abs().max())
        assert error < 3e-7, f"sgmorph tanh differs from torch.tanh by {error}"

    def parts(fn: Callable[[torch.Tensor], torch.Tensor]) -> Parts:
        def forward() -> None:
            for x in inputs:
                fn(x.detach())

        def backward() -> None:
            for x, gr in zip(inputs, grads):
                forward_backward(fn, x, gr)

        return {"forward": forward, "forward_backward": backward}

    rates = part_rates({"torch.tanh": parts(torch.tanh), "sgmorph tanh": parts(tanh)}, args.runs, args.calls)
    print(report(rates, "torch.tanh", "sgmorph tanh", "ratio_to_torch", args.threads))


if __name__ == "__main__":
    main()
