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
from functools import lru_cache

import torch

from sgmorph.config import PRECISIONS


NATIVE_BFLOAT16_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "bf16"})
"""CPU feature flags of native bfloat16 dot products (x86 AVX512-BF16 and AMX, Arm's BF16)."""


@lru_cache(maxsize=None)  # read once: precisions are resolved at every update
def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> frozenset[str] | None:
    """The feature flags the kernel reports for the first CPU, or None where it cannot be read."""
    try:
        with open(cpuinfo, encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("flags", "Features"):
                    return frozenset(value.split())
    except OSError:
        pass
    return None


def native_bfloat16(flags: frozenset[str] | None = None) -> bool:
    """Whether this CPU multiplies bfloat16 natively (flags: cpu_flags() unless given).

    oneDNN's own check also answers yes on plain AVX-512, where it emulates bfloat16 at a
    fraction of the float32 speed, so the CPU's flags decide; unknown flags mean no.
    """
    flags = cpu_flags() if flags is None else flags
    return bool(flags and flags & NATIVE_BFLOAT16_FLAGS)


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
