"""Optimiser and target-network machinery shared by SAC, Graph-SAC and distillation."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterable, Iterator

import torch
from torch import Tensor, nn


def make_adam(groups: Iterable[tuple[Iterable[nn.Parameter], float]]) -> torch.optim.Adam:
    """One Adam over several parameter groups (each with its own learning rate), fused kernels
    (on the CPU and on CUDA: its step counts stay on the parameters' device, no host sync).

    A single optimiser step for actor and critic saves one pass of Python overhead per update.
    """
    param_groups = [{"params": list(params), "lr": lr} for params, lr in groups]
    try:
        return torch.optim.Adam(param_groups, fused=True)
    except (RuntimeError, TypeError):  # a torch build without fused CPU Adam
        return torch.optim.Adam(param_groups, foreach=True)


def to_floats(stats: dict[str, Tensor]) -> dict[str, float]:
    """Python floats of an update's statistics (0-d tensors on the device): one host sync for
    all of them. Update loops keep the tensors and call this once per episode or log step."""
    if not stats:
        return {}
    return dict(zip(stats, torch.stack([v.detach().float() for v in stats.values()]).tolist()))


@contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """Evaluate `module` without gradients to its weights (gradients still flow to its inputs):
    the critic inside the policy loss, which trains the actor alone."""
    module.requires_grad_(False)
    try:
        yield
    finally:
        module.requires_grad_(True)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging θ̂ <- (1 - τ) θ̂ + τ θ (the soft target update of SAC)."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def module_tensors(modules: dict[str, nn.Module], optimizer: torch.optim.Optimizer | None) -> dict[str, Tensor]:
    """Flat name -> tensor map of module weights and Adam state (for safetensors)."""
    out = {f"{name}.{key}": t.detach().contiguous() for name, m in modules.items() for key, t in m.state_dict().items()}
    if optimizer is not None:
        params = [p for g in optimizer.param_groups for p in g["params"]]
        for i, p in enumerate(params):
            for key, value in optimizer.state.get(p, {}).items():
                out[f"optim.{i}.{key}"] = torch.as_tensor(value).detach().clone().contiguous()
    return out


def load_module_tensors(
    modules: dict[str, nn.Module], optimizer: torch.optim.Optimizer | None, tensors: dict[str, Tensor]
) -> None:
    """Inverse of module_tensors: load weights (strictly) and, when present, the Adam state,
    each on the device of its parameter (a checkpoint saved on one device resumes on another)."""
    for name, m in modules.items():
        prefix = f"{name}."
        m.load_state_dict({k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)})
    if optimizer is None:
        return
    params = [p for g in optimizer.param_groups for p in g["params"]]
    for i, p in enumerate(params):
        state = {k.split(".", 2)[2]: v.to(p.device, copy=True) for k, v in tensors.items() if k.startswith(f"optim.{i}.")}
        if state:
            optimizer.state[p] = state
