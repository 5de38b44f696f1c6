"""Ranking of the candidate pool and selection of the next robot (paper, section
"Morphology Optimization": greedy, or with probability proportional to
f(r) = log(k + 2) - log(r) for the candidate of rank r among k candidates)."""

from __future__ import annotations

from typing import Literal, Sequence

import numpy as np


SelectMode = Literal["greedy", "rank"]


def rank_order(scores: Sequence[float]) -> list[int]:
    """Indices of the candidates, best score first (ties keep their order): P̂_G of the paper."""
    return sorted(range(len(scores)), key=lambda i: -float(scores[i]))


def rank_selection_probabilities(k: int) -> np.ndarray:
    """p(r) ∝ log(k + 2) - log(r) for ranks r = 1..k (section "Morphology Optimization") -> [k]."""
    if k < 1:
        raise ValueError("selection needs at least one candidate")
    f = np.log(k + 2) - np.log(np.arange(1, k + 1))
    return f / f.sum()


def select_rank(k: int, mode: SelectMode, rng: np.random.Generator) -> int:
    """The rank (1 = best) of the candidate to build next: 1 for greedy, else drawn by
    rank_selection_probabilities."""
    if mode == "greedy":
        return 1
    if mode == "rank":
        return int(rng.choice(k, p=rank_selection_probabilities(k))) + 1
    raise ValueError(f"unknown selection {mode!r} (greedy or rank)")
