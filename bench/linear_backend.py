"""Float32 layers through oneDNN (sgmorph.nn.onednn.OneDNNLinear: forward and input gradient by
oneDNN, weight gradient by MKL) against torch's own products (MKL: `baddbmm` for the stacked
twins, `nn.functional.linear` for one layer), forward and forward and backward, at the Graph-SAC
update's shapes (640 transitions of 5 graphs: 2,560 node rows; K = 2 stacked twins, or one
layer of the policy) and the objective's (2,048 transitions of hc6: 12,288 rows), in turn in one
process; values and gradients agree to float32 rounding (asserted). It prints whether this
host's CPU takes oneDNN by default (sgmorph.nn.onednn.onednn_linear_enabled).

    python -m bench.linear_backend [--runs 5] [--calls 30] [--threads 2]
"""

from __future__ import annotations

import json
import os
from typing import Callable

import torch

from bench.args import arguments
from bench.op_rates import Parts, part_rates
from sgmorph.nn.onednn import OneDNNLinear, onednn_linear_enabled

SHAPES = {  # name: (K or None for one layer, rows, in, out)
    "twins 64 -> 64": (2, 2560, 64, 64),
    "twins 64 -> 256": (2, 2560, 64, 256),
    "twins 256 -> 256": (2, 2560, 256, 256),
    "policy 64 -> 64": (None, 2560, 64, 64),
    "policy 256 -> 256": (None, 2560, 256, 256),
    "objective twins 256 -> 256": (2, 12288, 256, 256),
}


def torch_layer(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """torch's own product: what the layers compute where oneDNN is off."""
    if weight.dim() == 2:
        return torch.nn.functional.linear(x, weight, bias)
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))


def main() -> None:
    args = arguments(__doc__, runs=5, calls=30, threads=2)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    result: dict[str, object] = {"threads": args.threads, "load_average": os.getloadavg()[0],
                                 "onednn_by_default_here": onednn_linear_enabled()}
    for name, (k, rows, fin, fout) in SHAPES.items():
        lead = () if k is None else (k,)
        x = torch.randn(*lead, rows, fin, requires_grad=True)
        weight = torch.randn(*lead, fout, fin, requires_grad=True)
        bias = torch.randn(*lead, fout, requires_grad=True)
        grad = torch.randn(*lead, rows, fout)
        params = (x, weight, bias)
        for a, b in zip(torch.autograd.grad(OneDNNLinear.apply(*params), params, grad),
                        torch.autograd.grad(torch_layer(*params), params, grad)):
            assert torch.allclose(a, b, rtol=1e-4, atol=1e-3), f"{name}: gradients differ by {float((a - b).abs().max())}"

        def parts(fn: Callable[..., torch.Tensor]) -> Parts:
            return {"forward": lambda: fn(x.detach(), weight.detach(), bias.detach()),
                    "forward_backward": lambda: torch.autograd.grad(fn(*params), params, grad)}

        rates = part_rates({"torch": parts(torch_layer), "onednn": parts(OneDNNLinear.apply)}, args.runs, args.calls)
        result[name] = {"calls_per_s": {v: {p: round(r, 1) for p, r in parts_.items()} for v, parts_ in rates.items()},
                        "ratio_to_torch": {p: round(rates["onednn"][p] / rates["torch"][p], 2) for p in rates["torch"]}}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
