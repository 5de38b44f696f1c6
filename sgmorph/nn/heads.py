"""Tanh-squashed Gaussian policies: sampling with the reparameterisation trick, exact
log-probabilities including the tanh change of variables, and the Gaussian KL used for
GNN-to-MLP transfer (paper, Eq. Transf::policy).

All functions work element-wise: one Gaussian per action dimension (MLP) or per node (GNN).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
LOG_2 = math.log(2.0)


def split_mean_log_std(out: Tensor, log_std_min: float, log_std_max: float) -> tuple[Tensor, Tensor]:
    """Split a head's last dimension [..., 2 * A] into mean [..., A] and clamped log-std [..., A]."""
    mean, log_std = out.chunk(2, dim=-1)
    return mean, log_std.clamp(log_std_min, log_std_max)


def tanh_log_abs_det(u: Tensor) -> Tensor:
    """log |d tanh(u) / du| = log(1 - tanh(u)^2), computed stably as 2 (log 2 - u - softplus(-2u))."""
    return 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))


def sample_tanh_gaussian(mean: Tensor, log_std: Tensor, deterministic: bool = False) -> tuple[Tensor, Tensor]:
    """Draw a = tanh(mean + std * eps) and return (a, log pi(a)) element-wise.

    log pi(a) = log N(u; mean, std) - log(1 - tanh(u)^2), u the pre-squash sample;
    deterministic=True uses u = mean.
    """
    eps = torch.zeros_like(mean) if deterministic else torch.randn_like(mean)
    return tanh_gaussian_from_noise(mean, log_std, eps)


def tanh_gaussian_from_noise(mean: Tensor, log_std: Tensor, eps: Tensor) -> tuple[Tensor, Tensor]:
    """(a, log pi(a)) of the reparameterised sample a = tanh(mean + exp(log_std) eps), element-wise."""
    u = mean + log_std.exp() * eps
    log_normal = -0.5 * eps.square() - log_std - LOG_SQRT_2PI
    return torch.tanh(u), log_normal - tanh_log_abs_det(u)


def gaussian_kl(mean_p: Tensor, log_std_p: Tensor, mean_q: Tensor, log_std_q: Tensor) -> Tensor:
    """KL(p || q) between diagonal Gaussians, element-wise (sum over dimensions for the total)."""
    var_ratio = (2.0 * (log_std_p - log_std_q)).exp()
    mean_term = (mean_p - mean_q).square() * (-2.0 * log_std_q).exp()
    return log_std_q - log_std_p + 0.5 * (var_ratio + mean_term - 1.0)
