"""Matrix-product precision of the networks: float32, or bfloat16 with float32 weights.

With "bfloat16" the hidden layers' matrix products run under torch's bfloat16 autocast
(inputs rounded to bfloat16, products accumulated in float32 by oneDNN) while weights,
optimiser state, losses and every network's last layer stay float32: Q values, action
means and log-stds are never rounded to bfloat16's 3 significant digits. On CPUs with
native bfloat16 dot products (AVX512-BF16, AMX) this doubles the speed of the products
(measured in bench/sac_update.py and bench/graph_sac_update.py); see docs/decisions.md.

On a CUDA GPU "auto" is float32 with TF32 tensor-core products ("tf32") where the GPU has
TF32 (compute capability 8.0, Ampere, and later), else float32: on networks this small
bfloat16 autocast adds kernel launches (casts of every weight, the frozen and target
critics' at every forward) that a launch-bound GPU update pays for, so "auto" picks it
on a GPU only once bench/device.py has shown it faster there. "bfloat16" asks for the same
autocast on the GPU's device type.

cuBLAS's float32 product mode is a setting of the process: matmul_precision writes it
(TF32 for "tf32", IEEE for any other precision on CUDA) only when it differs, so a process
that uses one precision sets it once, and leaves it set.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from functools import lru_cache

import torch

from sgmorph.config import PRECISIONS
from sgmorph.nn.device import CPU


NATIVE_BFLOAT16_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "bf16"})
"""CPU feature flags of native bfloat16 dot products (x86 AVX512-BF16 and AMX, Arm's BF16)."""


@lru_cache(maxsize=None)  # read once: precisions are resolved at every update
def cpu_info(cpuinfo: str = "/proc/cpuinfo") -> tuple[str | None, frozenset[str] | None]:
    """(vendor, feature flags) the kernel reports for the first CPU; None where it cannot be read."""
    vendor: str | None = None
    try:
        with open(cpuinfo, encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "vendor_id":
                    vendor = value.strip()
                elif key.strip() in ("flags", "Features"):
                    return vendor, frozenset(value.split())
    except OSError:
        pass
    return vendor, None


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> frozenset[str] | None:
    """The feature flags the kernel reports for the first CPU, or None where it cannot be read."""
    return cpu_info(cpuinfo)[1]


def native_bfloat16(flags: frozenset[str] | None = None) -> bool:
    """Whether this CPU multiplies bfloat16 natively (flags: cpu_flags() unless given).

    oneDNN's own check also answers yes on plain AVX-512, where it emulates bfloat16 at a
    fraction of the float32 speed, so the CPU's flags decide; unknown flags mean no.
    """
    flags = cpu_flags() if flags is None else flags
    return bool(flags and flags & NATIVE_BFLOAT16_FLAGS)


TF32 = "tf32"
"""What "auto" resolves to on a CUDA GPU with TF32 (Ampere and later): float32 with TF32 products."""

TF32_CAPABILITY = (8, 0)
"""The first CUDA compute capability with TF32 tensor cores (Ampere)."""


@lru_cache(maxsize=None)  # asked at every update; a device's capability does not change
def cuda_capability(device: torch.device) -> tuple[int, int]:
    """The compute capability of the CUDA device `device` (not of torch's current device)."""
    return tuple(torch.cuda.get_device_capability(device))  # type: ignore[return-value]


def resolve_precision(precision: str, device: torch.device = CPU) -> str:
    """"float32", "bfloat16" or "tf32" for a setting of PRECISIONS (or a resolved value) on
    `device`. "auto" is bfloat16 on a CPU that multiplies it natively (native_bfloat16()),
    else float32; on CUDA it is "tf32" where `device` has TF32 (TF32_CAPABILITY), else
    float32. "tf32" means float32 on the CPU."""
    if precision not in (*PRECISIONS, TF32):
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    if precision == "auto" and device.type == "cuda":
        return TF32 if cuda_capability(device) >= TF32_CAPABILITY else "float32"
    if precision == "auto":
        return "bfloat16" if native_bfloat16() else "float32"
    if precision == TF32 and device.type != "cuda":
        return "float32"
    return precision


def matmul_precision(precision: str, device: torch.device = CPU) -> AbstractContextManager[None]:
    """Context in which the networks' hidden matrix products on `device` run in `precision`
    (on CUDA it also sets the process's float32 product mode, set_cuda_tf32)."""
    resolved = resolve_precision(precision, device)
    if device.type == "cuda":
        set_cuda_tf32(resolved == TF32)
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=resolved == "bfloat16")


def set_cuda_tf32(enabled: bool) -> None:
    """float32 CUDA matrix products on TF32 tensor cores (10-bit mantissa inputs, float32 sums)
    or in IEEE float32, for the whole process; written only when it differs. It goes through
    torch.backends.cuda.matmul.allow_tf32, which keeps torch's two views of the setting in
    step (writing fp32_precision alone leaves torch.get_float32_matmul_precision and every
    reader of allow_tf32, torch.compile's among them, raising); the CPU's setting is left alone."""
    if torch.backends.cuda.matmul.allow_tf32 != enabled:
        torch.backends.cuda.matmul.allow_tf32 = enabled


def full_precision(device_type: str = "cpu") -> AbstractContextManager[None]:
    """Context that computes in float32 even inside matmul_precision("bfloat16") (last layers)."""
    return torch.autocast(device_type, enabled=False)
