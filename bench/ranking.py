"""How well a score ranks the labelled designs of a benchmark (bench/labelled.py), graph by graph.

A row pools, over graphs with equal weights, the within-graph rank agreement of a score with
each target (the evaluation return, its early and late parts) and the top-1 regret. The
intervals resample the designs within each graph (BOOTSTRAP resamples, seeded): the labels are
fixed trainings and the question is how the score ranks designs like these.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.stats import kendalltau, spearmanr

BOOTSTRAP = 1000
TARGETS = {"return": "achieved", "early": "early_return", "late": "late_return"}
"""Row key -> label field ranked against."""


def _agreement(score: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(Kendall τ-b, Spearman ρ) of one graph's designs; 0 where either side has no spread."""
    if np.ptp(score) == 0 or np.ptp(target) == 0:
        return 0.0, 0.0
    return float(kendalltau(score, target, variant="b").statistic), float(spearmanr(score, target).statistic)


def _pooled(groups: list[np.ndarray], score: np.ndarray, labels: dict[str, np.ndarray]) -> dict[str, float]:
    """The row's statistics for one set of index groups (the designs of each graph)."""
    out: dict[str, float] = {}
    for key, field in TARGETS.items():
        values = np.array([_agreement(score[g], labels[field][g]) for g in groups])
        out[f"tau_{key}"], out[f"rho_{key}"] = values.mean(axis=0)
    achieved = labels["achieved"]
    out["regret"] = float(np.mean([achieved[g].max() - achieved[g][np.argmax(score[g])] for g in groups]))
    return out


def ranking_row(labels: Sequence[dict[str, Any]], score: Sequence[float], seed: int = 0) -> dict[str, Any]:
    """Pooled within-graph τ-b and ρ of `score` (one per label) against the targets, the top-1
    regret, and a 95 % percentile interval of each over designs resampled within graphs."""
    score = np.asarray(score, dtype=np.float64)
    fields = {f: np.array([float(r[f]) for r in labels]) for f in TARGETS.values()}
    graphs = np.array([r["morphology"] for r in labels])
    groups = [np.flatnonzero(graphs == g) for g in np.unique(graphs)]
    row: dict[str, Any] = {"graphs": len(groups), "designs": len(labels), **_pooled(groups, score, fields)}
    rng = np.random.default_rng(seed)
    draws = [_pooled([rng.choice(g, len(g)) for g in groups], score, fields) for _ in range(BOOTSTRAP)]
    for key in list(draws[0]):
        low, high = np.percentile([d[key] for d in draws], [2.5, 97.5])
        row[f"{key}_interval"] = [float(low), float(high)]
    return row
