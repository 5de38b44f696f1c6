"""The statistics the advisor reports, from scipy.stats: rank correlations with bootstrap
intervals, a win rate with its interval, a paired test."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

BOOTSTRAP = 2000
"""Bootstrap resamples of the Spearman intervals."""


@dataclass(frozen=True)
class Interval:
    low: float | None
    high: float | None

    def to_json(self) -> list[float | None]:
        return [self.low, self.high]


def win_rate_interval(wins: int, pairs: int) -> Interval:
    """95 % Wilson interval of the win rate (scipy.stats.binomtest)."""
    from scipy.stats import binomtest

    ci = binomtest(wins, pairs).proportion_ci(confidence_level=0.95, method="wilson")
    return Interval(float(ci.low), float(ci.high))


def paired_p_value(proposed: Sequence[float], control: Sequence[float]) -> float | None:
    """One-sided Wilcoxon signed-rank test that proposals achieve more than their paired
    controls (scipy.stats.wilcoxon); None when every difference is zero."""
    from scipy.stats import wilcoxon

    diff = np.asarray(proposed, dtype=np.float64) - np.asarray(control, dtype=np.float64)
    if not np.any(diff != 0):
        return None
    return float(wilcoxon(diff, alternative="greater", zero_method="zsplit").pvalue)


def rank_correlation(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Spearman's ρ (scipy.stats.spearmanr); None for fewer than 3 pairs or no spread."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(spearmanr(x, y).statistic)


def within_graph_correlation(graphs: Sequence[str], x: Sequence[float], y: Sequence[float],
                             min_designs: int = 3) -> float | None:
    """The mean over graphs (with at least `min_designs` designs) of Spearman's ρ within each."""
    graphs, x, y = np.asarray(graphs), np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    values = []
    for g in np.unique(graphs):
        rho = rank_correlation(x[graphs == g], y[graphs == g]) if np.sum(graphs == g) >= min_designs else None
        if rho is not None:
            values.append(rho)
    return float(np.mean(values)) if values else None


def bootstrap_interval(graphs: Sequence[str], x: Sequence[float], y: Sequence[float],
                       statistic: Callable[[np.ndarray, np.ndarray, np.ndarray], float | None],
                       seed: int = 0) -> Interval:
    """95 % percentile interval of statistic(graphs, x, y) over designs resampled with
    replacement within each graph (BOOTSTRAP resamples, seeded)."""
    graphs, x, y = np.asarray(graphs), np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(graphs == g) for g in np.unique(graphs)]
    values = []
    for _ in range(BOOTSTRAP):
        idx = np.concatenate([rng.choice(g, len(g)) for g in groups])
        value = statistic(graphs[idx], x[idx], y[idx])
        if value is not None:
            values.append(value)
    if len(values) < BOOTSTRAP // 2:  # most resamples had no spread: no interval to speak of
        return Interval(None, None)
    low, high = np.percentile(values, [2.5, 97.5])
    return Interval(float(low), float(high))
