"""Matrix-product precision of the networks: float32, or bfloat16 with float32 weights.

With "bfloat16" the hidden layers' matrix products run under torch's bfloat16 autocast
(inputs rounded to bfloat16, products accumulated in float32 by oneDNN) while weights,
optimiser state, losses and every network's last layer stay float32: Q values, action
means and log-stds are never rounded to bfloat16's 3 significant digits. On CPUs with
native bfloat16 dot products (AVX512-BF16, AMX) this doubles the speed of the products
(measured in bench/sac_update.py and bench/graph_sac_update.py); see docs/decisions.md.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

import torch

from sgmorph.config import PRECISIONS


def native_bfloat16() -> bool:
    """Whether oneDNN multiplies bfloat16 natively on this CPU."""
    supported = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(supported is not None and supported())


def resolve_precision(precision: str) -> str:
    """"float32" or "bfloat16" for a setting of PRECISIONS ("auto" decided by native_bfloat16())."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    if precision == "auto":
        return "bfloat16" if native_bfloat16() else "float32"
    return precision


def matmul_precision(precision: str) -> AbstractContextManager[None]:
    """Context in which the networks' hidden matrix products run in `precision`."""
    return torch.autocast("cpu", dtype=torch.bfloat16, enabled=resolve_precision(precision) == "bfloat16")


def full_precision() -> AbstractContextManager[None]:
    """Context that computes in float32 even inside matmul_precision("bfloat16") (last layers)."""
    return torch.autocast("cpu", enabled=False)
