"""Gradient ascent on ξ (paper, Appendix "Continuous Design Optimization": the objective of
Eq. mopt is differentiable in the design, so a gradient method can replace PSO where a
cheaper, local search will do).

Adam on the free design parameters in the normalised space [-1, 1], clamped to the bounds
after every step; several starts are optimised together in one batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sgmorph.design.objective import Objective
from sgmorph.design.pinning import PinnedSpace


@dataclass(frozen=True)
class AscentResult:
    """Best design over all starts and the final score of every start."""

    design: np.ndarray
    score: float
    finals: np.ndarray
    """[starts, dim] designs reached by every start."""
    final_scores: np.ndarray


def gradient_ascent(
    objective: Objective,
    pinned: PinnedSpace,
    starts: int = 8,
    steps: int = 100,
    lr: float = 0.05,
    seed: int = 0,
) -> AscentResult:
    """Maximise objective.differentiable over the free parameters of `pinned` from `starts`
    uniformly random points with Adam (learning rate in normalised units)."""
    space = pinned.space
    rng = np.random.default_rng(seed)
    unit = torch.tensor(rng.uniform(-1.0, 1.0, (starts, pinned.num_free)), requires_grad=True)
    free = torch.as_tensor(pinned.free)
    base = torch.as_tensor(pinned.designs(np.zeros((starts, pinned.num_free))))
    low = torch.as_tensor(space.low)
    high = torch.as_tensor(space.high)
    optimizer = torch.optim.Adam([unit], lr=lr)

    def designs_of(u: torch.Tensor) -> torch.Tensor:
        free_values = low[free] + (u + 1.0) * 0.5 * (high[free] - low[free])
        return base.index_put((torch.arange(starts)[:, None], free[None, :]), free_values)

    for _ in range(steps if pinned.num_free else 0):
        score = objective.differentiable(designs_of(unit))
        (grad,) = torch.autograd.grad(-score.sum(), unit)  # leaves the generalist's .grad alone
        unit.grad = grad
        optimizer.step()
        with torch.no_grad():
            unit.clamp_(-1.0, 1.0)
    finals = designs_of(unit.detach()).numpy()
    final_scores = objective(finals)
    best = int(np.argmax(final_scores))
    return AscentResult(finals[best].copy(), float(final_scores[best]), finals, final_scores)
