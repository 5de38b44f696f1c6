"""The statistics of `verify` and of the advisor's calibration (scipy.stats).

A check compares each proposal with its controls under every training seed. The pairs
(proposal, control, seed) of one proposal all reuse that proposal's trained returns, so they
are not independent: the win rate's interval, the median difference's interval and the
paired test here take the *proposal* as their unit (`compare_by_proposal`). A tie counts as
half a win everywhere.

Rank agreement between score and achieved is one statistic over all designs of a graph,
Kendall's τ-b (and Spearman's ρ), pooled over graphs with weights n_g − 1
(`within_graph_agreement`); its interval resamples graphs and the designs within them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Callable, Hashable, Sequence

import numpy as np

BOOTSTRAP = 2000
"""Bootstrap resamples of every interval here."""
CONFIDENCE = 0.95
MIN_DESIGNS_PER_GRAPH = 3
"""A graph counts towards the within-graph rank agreement with at least this many designs."""
WEIGHTING = "n_g - 1"
"""How graphs are pooled: graph g's τ-b (or ρ) over its n_g designs weighs n_g − 1. That is the
inverse of Spearman's null variance 1/(n_g − 1), and within a factor 1.2–2.3 of the inverse of
τ-b's (2(2n + 5) / (9n(n − 1))) for every n: larger graphs count more, none dominates."""


@dataclass(frozen=True)
class Interval:
    low: float | None
    high: float | None

    def to_json(self) -> list[float | None]:
        return [self.low, self.high]


NO_INTERVAL = Interval(None, None)


def tie_half(proposed: Sequence[float], control: Sequence[float]) -> np.ndarray:
    """Per pair, the proposal's share of the win: 1 when it achieved more, ½ on a tie, 0 when less."""
    p, c = np.asarray(proposed, dtype=np.float64), np.asarray(control, dtype=np.float64)
    return (p > c) + 0.5 * (p == c)


def by_proposal(proposal: Sequence[Hashable], values: Sequence[float]) -> np.ndarray:
    """The values of pairs as rows of proposals, [proposals, most pairs of one], NaN-padded; rows in
    the order the proposals first appear."""
    rows: dict[Hashable, list[float]] = {}
    for key, value in zip(proposal, values, strict=True):
        rows.setdefault(key, []).append(float(value))
    width = max((len(r) for r in rows.values()), default=0)
    return np.array([r + [np.nan] * (width - len(r)) for r in rows.values()], dtype=np.float64).reshape(len(rows), width)


def proposal_bootstrap(rows: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray], seed: int = 0,
                       n_resamples: int = BOOTSTRAP) -> Interval:
    """95 % BCa interval (scipy.stats.bootstrap) of `statistic` over the pooled pairs, resampling
    proposals (rows of by_proposal) with all their controls and seeds. statistic(pairs [..., n]) ->
    [...] ignores NaN (the padding). None for fewer than 2 proposals or no spread between them.

    BCa rather than the percentile interval: on simulated checks with no effect (21 proposals, 2
    controls, 2 seeds) it covers a win rate of 50 % in 95 % of them, the percentile one in 94 %."""
    from scipy.stats import DegenerateDataWarning, bootstrap

    if len(rows) < 2:
        return NO_INTERVAL

    def pooled(index: np.ndarray, axis: int = -1) -> np.ndarray:
        return statistic(rows[index].reshape(*index.shape[:-1], -1))

    with warnings.catch_warnings():  # no spread: scipy warns and gives NaN, which is reported as None
        warnings.simplefilter("ignore", DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        ci = bootstrap((np.arange(len(rows)),), pooled, vectorized=True, n_resamples=n_resamples, method="BCa",
                       confidence_level=CONFIDENCE, rng=np.random.default_rng(seed)).confidence_interval
    if not (np.isfinite(ci.low) and np.isfinite(ci.high)):
        return NO_INTERVAL
    return Interval(float(ci.low), float(ci.high))


def proposal_p_value(differences: np.ndarray) -> float | None:
    """One-sided p-value that proposals achieve more than their controls, by proposal: the
    Wilcoxon signed-rank test (scipy.stats.wilcoxon, zero differences split half and half) of
    one mean (proposal − control) difference per proposal (rows of by_proposal); None when
    every one is zero.

    The signed-rank test rather than a sign-flip permutation test of the mean: its null
    distribution is exact and deterministic at these sizes (2^21 sign flips for 21 proposals
    would be sampled, so the p-value would depend on a seed), and one design that learned to run
    while its control fell does not decide it alone. Under no effect, proposals and controls
    are exchangeable, so the per-proposal differences are symmetric about 0, which is the
    test's null."""
    from scipy.stats import wilcoxon

    means = np.nanmean(differences, axis=1)
    if not np.any(means != 0):
        return None
    return float(wilcoxon(means, alternative="greater", zero_method="zsplit").pvalue)


def win_rate_interval(wins: np.ndarray, seed: int = 0, n_resamples: int = BOOTSTRAP) -> Interval:
    """95 % interval of the win rate (wins / pairs), resampling proposals: `wins` are the pairs'
    win shares (tie_half) as rows of by_proposal."""
    return proposal_bootstrap(wins, lambda pairs: np.nanmean(pairs, axis=-1), seed, n_resamples)


def median_difference_interval(differences: np.ndarray, seed: int = 0, n_resamples: int = BOOTSTRAP) -> Interval:
    """95 % interval of the median paired difference (proposal − control), resampling proposals:
    `differences` as rows of by_proposal."""
    return proposal_bootstrap(differences, lambda pairs: np.nanmedian(pairs, axis=-1), seed, n_resamples)


@dataclass(frozen=True)
class PairedComparison:
    """Proposals against one arm of controls, by proposal."""

    pairs: int
    wins: float
    """Pairs the proposal achieved more in, a tie counting half."""
    win_rate_interval: Interval
    p_value: float | None
    median_difference: float
    """Median of the paired differences (proposal − control): shift-invariant, unlike the ratio."""
    median_difference_interval: Interval
    proposed_mean: float
    control_mean: float

    @property
    def win_rate(self) -> float:
        return self.wins / self.pairs

    @property
    def ratio(self) -> float | None:
        """Mean achieved of the proposals over the controls'; None when the controls' mean is <= 0."""
        return self.proposed_mean / self.control_mean if self.control_mean > 0 else None

    def to_json(self) -> dict[str, Any]:
        return {"pairs": self.pairs, "wins": self.wins, "win_rate": self.win_rate,
                "win_rate_interval": self.win_rate_interval.to_json(), "p_value": self.p_value,
                "median_difference": self.median_difference,
                "median_difference_interval": self.median_difference_interval.to_json(),
                "proposed_mean": self.proposed_mean, "control_mean": self.control_mean, "ratio": self.ratio}


def compare_by_proposal(proposal: Sequence[Hashable], proposed: Sequence[float], control: Sequence[float],
                        seed: int = 0, n_resamples: int = BOOTSTRAP) -> PairedComparison:
    """The statistics of pairs (proposal id, the proposal's achieved, its control's achieved), one
    per (proposal, control, seed): win rate with its by-proposal interval, the by-proposal test,
    the median difference with its by-proposal interval, the means and their ratio."""
    p, c = np.asarray(proposed, dtype=np.float64), np.asarray(control, dtype=np.float64)
    if len(p) == 0:
        raise ValueError("no pairs to compare")
    wins, differences = by_proposal(proposal, tie_half(p, c)), by_proposal(proposal, p - c)
    return PairedComparison(
        pairs=len(p), wins=float(np.sum(tie_half(p, c))),
        win_rate_interval=win_rate_interval(wins, seed, n_resamples),
        p_value=proposal_p_value(differences),
        median_difference=float(np.median(p - c)),
        median_difference_interval=median_difference_interval(differences, seed, n_resamples),
        proposed_mean=float(np.mean(p)), control_mean=float(np.mean(c)))


def rank_correlation(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Spearman's ρ (scipy.stats.spearmanr); None for fewer than 3 pairs or no spread."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(spearmanr(x, y).statistic)


def kendall_tau_b_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Kendall's τ-b of each row of x and y ([..., n]): (concordant − discordant) pairs over
    sqrt(pairs untied in x × pairs untied in y), as scipy.stats.kendalltau(variant="b"); NaN
    for a row without spread."""
    i, j = np.triu_indices(x.shape[-1], 1)
    sx, sy = np.sign(x[..., i] - x[..., j]), np.sign(y[..., i] - y[..., j])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sum(sx * sy, axis=-1) / np.sqrt(np.sum(sx != 0, axis=-1) * np.sum(sy != 0, axis=-1))


def spearman_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's ρ of each row of x and y ([..., n]), average ranks for ties, as
    scipy.stats.spearmanr; NaN entries (padding) are left out; NaN for a row without spread."""
    from scipy.stats import rankdata

    rx, ry = rankdata(x, axis=-1, nan_policy="omit"), rankdata(y, axis=-1, nan_policy="omit")
    rx, ry = rx - np.nanmean(rx, axis=-1, keepdims=True), ry - np.nanmean(ry, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nansum(rx * ry, axis=-1) / np.sqrt(np.nansum(rx * rx, axis=-1) * np.nansum(ry * ry, axis=-1))


_ROW_STATISTICS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "kendall_tau_b": kendall_tau_b_rows, "spearman": spearman_rows}


@dataclass(frozen=True)
class RankAgreement:
    """Within-graph rank agreement of score and achieved, pooled over graphs (WEIGHTING)."""

    kendall_tau_b: float | None
    kendall_tau_b_interval: Interval
    spearman: float | None
    spearman_interval: Interval
    graphs: int
    """Graphs counted: MIN_DESIGNS_PER_GRAPH or more designs, with spread in score and achieved."""
    graphs_skipped: int
    designs: int
    """Designs of the graphs counted."""

    def to_json(self) -> dict[str, Any]:
        return {"kendall_tau_b": self.kendall_tau_b, "kendall_tau_b_interval": self.kendall_tau_b_interval.to_json(),
                "spearman": self.spearman, "spearman_interval": self.spearman_interval.to_json(),
                "graphs": self.graphs, "graphs_skipped": self.graphs_skipped, "designs": self.designs,
                "weighting": WEIGHTING}


def _pooled(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Σ w v / Σ w over the last axis, leaving out NaN values; NaN where nothing is left."""
    w = np.where(np.isfinite(values), weights, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sum(w * np.nan_to_num(values), axis=-1) / np.sum(w, axis=-1)


def _interval(values: np.ndarray) -> Interval:
    """Percentile interval of bootstrap values; None when most resamples had no statistic."""
    values = values[np.isfinite(values)]
    if len(values) < BOOTSTRAP // 2:
        return NO_INTERVAL
    low, high = np.percentile(values, [100 * (1 - CONFIDENCE) / 2, 100 * (1 + CONFIDENCE) / 2])
    return Interval(float(low), float(high))


def two_stage_resamples(groups: Sequence[np.ndarray], rng: np.random.Generator,
                        n_resamples: int = BOOTSTRAP) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """A hierarchical bootstrap, which scipy.stats.bootstrap does not do: each resample draws
    len(groups) groups with replacement, then each drawn group's members with replacement.
    Returns slots [n_resamples, len(groups)] (the group drawn in each slot), and per group k
    the flat indices into slots of the slots that drew it, and the indices of those slots'
    resampled members [slots that drew k, len(groups[k])]."""
    slots = rng.integers(len(groups), size=(n_resamples, len(groups)))
    order = np.argsort(slots.ravel(), kind="stable")
    where = np.split(order, np.cumsum(np.bincount(slots.ravel(), minlength=len(groups)))[:-1])
    picks = [g[rng.integers(len(g), size=(len(w), len(g)))] for w, g in zip(where, groups)]
    return slots, where, picks


def _groups(graphs: np.ndarray) -> list[np.ndarray]:
    return [np.flatnonzero(graphs == g) for g in dict.fromkeys(graphs.tolist())]


def within_graph_agreement(graphs: Sequence[str], x: Sequence[float], y: Sequence[float],
                           min_designs: int = MIN_DESIGNS_PER_GRAPH, seed: int = 0) -> RankAgreement:
    """Kendall's τ-b and Spearman's ρ of x against y over all designs of each graph, pooled over
    the graphs with `min_designs` or more designs (and spread) with weights n_g − 1 (WEIGHTING).

    The 95 % intervals are percentile intervals of a two-stage bootstrap (two_stage_resamples,
    a numpy Generator seeded by `seed`): graphs, then the designs of each drawn graph, so the
    interval carries the spread between graphs and within them. A drawn graph whose resampled
    designs have no spread is left out of that resample. The interval errs wide: on 7 graphs
    of 3 or 6 bivariate-normal designs it covers the true τ in 99–100 % of draws, where
    resampling graphs alone covers it in 84–90 % (too narrow with few graphs)."""
    graphs, x, y = np.asarray(graphs), np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    groups = _groups(graphs)
    counted = [g for g in groups if len(g) >= min_designs and np.ptp(x[g]) > 0 and np.ptp(y[g]) > 0]
    point: dict[str, float | None] = {name: None for name in _ROW_STATISTICS}
    intervals: dict[str, Interval] = {name: NO_INTERVAL for name in _ROW_STATISTICS}
    if counted:
        weights = np.array([len(g) - 1 for g in counted], dtype=np.float64)
        slots, where, picks = two_stage_resamples(counted, np.random.default_rng(seed))
        for name, rows in _ROW_STATISTICS.items():
            point[name] = float(_pooled(np.array([rows(x[g], y[g]) for g in counted]), weights))
            resampled = np.full(slots.size, np.nan)
            for w, pick in zip(where, picks):
                resampled[w] = rows(x[pick], y[pick])
            intervals[name] = _interval(_pooled(resampled.reshape(slots.shape), weights[slots]))
    return RankAgreement(point["kendall_tau_b"], intervals["kendall_tau_b"], point["spearman"], intervals["spearman"],
                         len(counted), len(groups) - len(counted), int(sum(len(g) for g in counted)))


def overall_rank_correlation(graphs: Sequence[str], x: Sequence[float], y: Sequence[float],
                             seed: int = 0) -> tuple[float | None, Interval]:
    """Spearman's ρ over every design whatever its graph, with the 95 % percentile interval of the
    same two-stage bootstrap as within_graph_agreement (graphs, then designs within each)."""
    graphs, x, y = np.asarray(graphs), np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    rho = rank_correlation(x, y)
    if rho is None:
        return None, NO_INTERVAL
    groups = _groups(graphs)
    slots, where, picks = two_stage_resamples(groups, np.random.default_rng(seed))
    members = np.full((slots.size, max(len(g) for g in groups)), -1)  # [slot, member], -1 past a group's size
    for w, pick in zip(where, picks):
        members[w, :pick.shape[1]] = pick
    members = members.reshape(len(slots), -1)
    padded = members < 0
    values = spearman_rows(np.where(padded, np.nan, x[members]), np.where(padded, np.nan, y[members]))
    return rho, _interval(values)
