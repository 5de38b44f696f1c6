"""Multi-step quantities of stored episodes: n-step targets and Monte-Carlo returns-to-go.

Neither is in the paper, whose Graph-SAC bootstraps after one step (Eq. GNN::value). Both are
levers of the design score's horizon (docs/advisor.md): at γ = 0.975 a one-step critic learns
the long-horizon part of Q last, so a lab can try a target that sees further per update
(graph_sac.n_step) or a head regressed on the returns the stored episodes actually got
(graph_sac.mc_head).

The transitions of one design come in stored order, an episode's steps consecutive; an
episode ends at its terminated or truncated step (every stored episode has one: the store
and the importers mark the last step), and the last row ends one in any case.
"""

from __future__ import annotations

import torch
from torch import Tensor


def episode_ends(terminated: Tensor, truncated: Tensor) -> Tensor:
    """[M] bool: the rows that end an episode (terminated or truncated, and the last row)."""
    ends = terminated.bool() | truncated.bool()
    if ends.numel():
        ends[-1] = True
    return ends


def n_step_window(reward: Tensor, ends: Tensor, gamma: float, n: int) -> tuple[Tensor, Tensor, Tensor]:
    """The n-step return of each row, cut at its episode's end:

        R_t^(k) = Σ_{j<k} γ^j r_{t+j},   k = min(n, steps to the episode's end)

    -> (R [M], the row index of each window's last step [M], k [M]). The target of row t then
    bootstraps from the next state of its last step, discounted by γ^k (graph_q_target).
    """
    m = reward.shape[0]
    rows = torch.arange(m, device=reward.device)
    total, last = reward.clone(), rows.clone()
    open_ = ~ends
    for j in range(1, n):
        grow = open_.nonzero().squeeze(1)  # an open window never sits on the last row
        last[grow] += 1
        total[grow] += gamma**j * reward[last[grow]]
        open_ = open_ & ~ends[last]
    return total, last, last - rows + 1


def returns_to_go(reward: Tensor, ends: Tensor, gamma: float) -> Tensor:
    """The Monte-Carlo return-to-go of each row, G_t = r_t + γ G_{t+1} within its episode
    (G of an episode's last row is its reward): what the design head regresses on. [M]"""
    r, e = reward.double().tolist(), ends.tolist()
    g, running = [0.0] * len(r), 0.0
    for t in range(len(r) - 1, -1, -1):
        running = r[t] + (0.0 if e[t] else gamma * running)
        g[t] = running
    return torch.tensor(g, dtype=reward.dtype, device=reward.device)
