"""How well a score ranks the labelled designs of benchmark stores (bench/labelled.py), graph by graph.

A row gives, for every target (the evaluation return, its early and late parts), the
within-graph Kendall τ-b and Spearman ρ of the score, pooled over the (store, graph) groups
with their 95 % intervals (sgmorph.design.stats.within_graph_agreement: weights n_g − 1, a
two-stage bootstrap of groups, then designs within them), and the top-1 regret: the best
evaluation return of a group less that of the design the score ranks first, averaged over the
groups, with a percentile interval over the same kind of resamples.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from sgmorph.design.stats import BOOTSTRAP, Interval, two_stage_resamples, within_graph_agreement

TARGETS = {"return": "achieved", "early": "early_return", "late": "late_return"}
"""Row key -> label field ranked against."""


def regret(groups: Sequence[str], score: Sequence[float], achieved: Sequence[float],
           seed: int = 0) -> tuple[float, Interval]:
    """Mean over groups of (best achieved − achieved of the top-scored design), and its 95 %
    percentile interval over two-stage resamples (groups, then designs within each)."""
    graphs, s, y = np.asarray(groups), np.asarray(score, dtype=np.float64), np.asarray(achieved, dtype=np.float64)
    members = [np.flatnonzero(graphs == g) for g in dict.fromkeys(graphs.tolist())]
    point = float(np.mean([y[g].max() - y[g][np.argmax(s[g])] for g in members]))
    slots, where, picks = two_stage_resamples(members, np.random.default_rng(seed))
    per_slot = np.empty(slots.size)
    for w, pick in zip(where, picks):
        top = pick[np.arange(len(pick)), np.argmax(s[pick], axis=1)]
        per_slot[w] = y[pick].max(axis=1) - y[top]
    low, high = np.percentile(per_slot.reshape(slots.shape).mean(axis=1), [2.5, 97.5])
    return point, Interval(float(low), float(high))


def ranking_row(labels: Sequence[dict[str, Any]], score: Sequence[float], seed: int = 0) -> dict[str, Any]:
    """The row of `score` (one per label; labels carry their group in "group", else their
    graph): τ-b, ρ and their intervals against each target, and the top-1 regret."""
    groups = [str(r.get("group", r["morphology"])) for r in labels]
    row: dict[str, Any] = {"groups": len(set(groups)), "designs": len(labels)}
    for key, field in TARGETS.items():
        agreement = within_graph_agreement(groups, score, [float(r[field]) for r in labels], seed=seed)
        row[f"tau_{key}"], row[f"tau_{key}_interval"] = agreement.kendall_tau_b, agreement.kendall_tau_b_interval.to_json()
        row[f"rho_{key}"], row[f"rho_{key}_interval"] = agreement.spearman, agreement.spearman_interval.to_json()
    value, interval = regret(groups, score, [float(r["achieved"]) for r in labels], seed)
    row["regret"], row["regret_interval"] = value, interval.to_json()
    row["resamples"] = BOOTSTRAP
    return row


def group_mean_interval(values: Sequence[float], seed: int = 0, n_resamples: int = 10_000) -> list[float]:
    """95 % percentile interval of the mean of `values`, one per (store, graph) group, from
    resampling the groups (a share when the values are 0/1)."""
    x = np.asarray(values, dtype=np.float64)
    means = x[np.random.default_rng(seed).integers(len(x), size=(n_resamples, len(x)))].mean(axis=1)
    return [float(v) for v in np.percentile(means, [2.5, 97.5])]
