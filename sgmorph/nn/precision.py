"""Matrix-product precision of the networks: float32, or bfloat16 with float32 weights.

With "bfloat16" the hidden layers' matrix products run under torch's bfloat16 autocast
(inputs rounded to bfloat16, products accumulated in float32 by oneDNN) while weights,
optimiser state, losses and every network's last layer stay float32: Q values, action
means and log-stds are never rounded to bfloat16's 3 significant digits. On CPUs with
native bfloat16 dot products (AVX512-BF16, AMX) this doubles the speed of the products
(measured in bench/sac_update.py and bench/graph_sac_update.py); see docs/decisions.md.

On a CUDA GPU "auto" is bfloat16 where the GPU multiplies it natively
(torch.cuda.is_bf16_supported without emulation: Ampere and later), else float32 with
TF32 tensor-core products ("tf32"); the same autocast runs on the GPU's device type.
"""

from __future__ import annotations

from contextlib import AbstractContextManager, contextmanager
from functools import lru_cache
from typing import Iterator

import torch

from sgmorph.config import PRECISIONS
from sgmorph.nn.device import CPU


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


TF32 = "tf32"
"""What "auto" resolves to on a CUDA GPU without native bfloat16: float32 with TF32 products."""


def resolve_precision(precision: str, device: torch.device = CPU) -> str:
    """"float32", "bfloat16" or "tf32" for a setting of PRECISIONS (or a resolved value) on
    `device`. "auto" is bfloat16 where `device` multiplies it natively (native_bfloat16() on
    the CPU, torch.cuda.is_bf16_supported without emulation on CUDA), else float32 on the CPU
    and "tf32" on CUDA; "tf32" means float32 on the CPU."""
    if precision not in (*PRECISIONS, TF32):
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    if precision == "auto" and device.type == "cuda":
        return "bfloat16" if torch.cuda.is_bf16_supported(including_emulation=False) else TF32
    if precision == "auto":
        return "bfloat16" if native_bfloat16() else "float32"
    if precision == TF32 and device.type != "cuda":
        return "float32"
    return precision


def matmul_precision(precision: str, device: torch.device = CPU) -> AbstractContextManager[None]:
    """Context in which the networks' hidden matrix products on `device` run in `precision`."""
    resolved = resolve_precision(precision, device)
    if resolved == TF32:
        return _tf32_products()
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=resolved == "bfloat16")


@contextmanager
def _tf32_products() -> Iterator[None]:
    """float32 CUDA matrix products on TF32 tensor cores (10-bit mantissa inputs, float32 sums)."""
    before = torch.backends.cuda.matmul.fp32_precision
    torch.backends.cuda.matmul.fp32_precision = "tf32"
    try:
        yield
    finally:
        torch.backends.cuda.matmul.fp32_precision = before


def full_precision(device_type: str = "cpu") -> AbstractContextManager[None]:
    """Context that computes in float32 even inside matmul_precision("bfloat16") (last layers)."""
    return torch.autocast(device_type, enabled=False)
