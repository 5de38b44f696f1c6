"""sgmorph.nn.activations.tanh (2 σ(2x) - 1) against torch.tanh, forward and backward, on the
Graph-SAC update's tanh layers: the stacked critics' messages [2, 3840, 64] and hidden
states [2, 2560, 64] and the actor's [2560, 64] (640 transitions of 5 graphs), in turn in
one process; the values agree to 3e-7 (asserted).

    python -m bench.tanh [--runs 7] [--calls 200] [--threads 2]
"""

from __future__ import annotations

import json
import os
import statistics
import time
from typing import Callable

import torch

from bench.args import arguments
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
    variants = {"torch.tanh": torch.tanh, "sgmorph tanh": tanh}
    rates: dict[str, dict[str, list[float]]] = {name: {"forward": [], "forward_backward": []} for name in variants}
    for _ in range(args.runs):
        for name, fn in variants.items():
            for part, call in (("forward", lambda x, _g: fn(x.detach())),
                               ("forward_backward", lambda x, gr: forward_backward(fn, x, gr))):
                for x, gr in zip(inputs, grads):
                    call(x, gr)  # warm-up
                start = time.perf_counter()
                for _ in range(args.calls):
                    for x, gr in zip(inputs, grads):
                        call(x, gr)
                rates[name][part].append(args.calls / (time.perf_counter() - start))
    median = {name: {part: statistics.median(v) for part, v in parts.items()} for name, parts in rates.items()}
    print(json.dumps({
        "threads": args.threads, "load_average": os.getloadavg()[0],
        "calls_per_s": {name: {part: round(v, 1) for part, v in parts.items()} for name, parts in median.items()},
        "ratio_to_torch": {part: round(median["sgmorph tanh"][part] / median["torch.tanh"][part], 2)
                           for part in ("forward", "forward_backward")},
    }, indent=2))


if __name__ == "__main__":
    main()
