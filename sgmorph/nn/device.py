"""Where the networks compute: the `--device auto|cpu|cuda|cuda:N` setting and moving stored data there.

Every network, replay buffer and batch of sgmorph lives on one torch device; the CPU and
CUDA paths are the same code with another `device`. `resolve_device` turns the setting
into a torch.device ("auto": the first CUDA GPU torch sees, else the CPU) and refuses a
CUDA device torch does not see, before any work starts. A CUDA device it returns becomes
torch's current device, so that what acts on the current device (pinned memory, the
capability checks, a new CUDA context) acts on the chosen GPU and never opens one on cuda:0.
"""

from __future__ import annotations

import re

import torch
from torch import Tensor

from sgmorph.errors import SgmorphError

DEVICE_CHOICES = "auto|cpu|cuda|cuda:N"
"""The values of --device, as the help and errors show them."""
CPU = torch.device("cpu")

_CUDA = re.compile(r"cuda(?::(\d+))?")


class DeviceError(SgmorphError):
    """The device asked for is not there (e.g. --device cuda on a machine without a CUDA GPU)."""


def resolve_device(setting: str | torch.device = "auto") -> torch.device:
    """The torch.device of a --device setting: auto (cuda:0 if torch sees a CUDA GPU, else
    cpu), cpu, cuda (= cuda:0) or cuda:N. ValueError for another word; DeviceError for a
    CUDA device torch does not see. A CUDA device is made torch's current device."""
    if isinstance(setting, torch.device):
        setting = str(setting)
    text = setting.strip().lower()
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if text == "cpu" or (text == "auto" and not count):
        return CPU
    if text == "auto":
        return _current(0)
    match = _CUDA.fullmatch(text)
    if match is None:
        raise ValueError(f"must be one of {DEVICE_CHOICES}, not {setting!r}")
    index = int(match.group(1) or 0)
    if count == 0:
        raise DeviceError("no CUDA device: torch sees none")
    if index >= count:
        raise DeviceError(f"no CUDA device cuda:{index}: torch sees {count} (cuda:0 to cuda:{count - 1})")
    return _current(index)


def _current(index: int) -> torch.device:
    """cuda:`index`, made torch's current CUDA device."""
    torch.cuda.set_device(index)
    return torch.device(f"cuda:{index}")


def describe_device(device: torch.device) -> str:
    """The device as recorded and printed: "cpu", or "cuda:0 (NVIDIA H100 80GB HBM3)"."""
    if device.type == "cuda":
        return f"{device} ({torch.cuda.get_device_name(device)})"
    return str(device)


def to_device(tensor: Tensor, device: torch.device) -> Tensor:
    """`tensor` on `device`; stored (host) data bound for a GPU goes through pinned memory, so
    the copy is one DMA transfer that does not hold up the host."""
    if device.type == "cuda" and tensor.device.type == "cpu":
        return tensor.pin_memory().to(device, non_blocking=True)
    return tensor.to(device)


def generator_on(device: torch.device, seed: int | None) -> torch.Generator | None:
    """A seeded random generator on `device` (random indices are drawn where the data is), or
    None without a seed (torch's default generator of that device)."""
    return None if seed is None else torch.Generator(device=device).manual_seed(seed)
