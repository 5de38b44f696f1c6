"""verify's statistics by proposal: honest on simulated checks with no effect (where counting
pairs as independent is not), and equal to scipy.stats on data whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binomtest, bootstrap, kendalltau, spearmanr, wilcoxon

from sgmorph.design.stats import (BOOTSTRAP, by_proposal, compare_by_proposal, kendall_tau_b_rows,
                                  overall_rank_correlation, proposal_p_value, spearman_rows, tie_half,
                                  win_rate_interval, within_graph_agreement)

PROPOSALS, CONTROLS, SEEDS = 21, 2, 2
CHECKS = 500
RESAMPLES = 999
"""Fewer than verify's BOOTSTRAP, so that 500 checks take seconds."""


def null_check(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One check with no true effect: every design (proposal or control) has its own random
    effect (sd 1), every training seed adds noise of sd 0.2–1.0; a proposal's return is reused
    in every pair with its controls. (proposal id, proposed, control) per pair."""
    noise = rng.uniform(0.2, 1.0)
    proposed = rng.normal(size=(PROPOSALS, 1, 1)) + noise * rng.normal(size=(PROPOSALS, 1, SEEDS))
    control = rng.normal(size=(PROPOSALS, CONTROLS, 1)) + noise * rng.normal(size=(PROPOSALS, CONTROLS, SEEDS))
    ids = np.broadcast_to(np.arange(PROPOSALS)[:, None, None], control.shape)
    return ids.ravel(), np.broadcast_to(proposed, control.shape).ravel(), control.ravel()


@pytest.fixture(scope="module")
def null_checks() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(2026)
    return [null_check(rng) for _ in range(CHECKS)]


def test_by_proposal_statistics_are_honest_when_nothing_works(null_checks):
    """At 21 proposals, 2 controls and 2 seeds, the win rate's 95 % interval covers the true 50 %
    in at least 93 % of checks with no effect, and the test at 5 % rejects in at most 7 %."""
    covered = rejected = 0
    for k, (ids, proposed, control) in enumerate(null_checks):
        wins = by_proposal(ids, tie_half(proposed, control))
        interval = win_rate_interval(wins, seed=k, n_resamples=RESAMPLES)
        covered += interval.low <= 0.5 <= interval.high
        rejected += proposal_p_value(by_proposal(ids, proposed - control)) < 0.05
    assert covered / CHECKS >= 0.93, f"coverage {covered / CHECKS:.1%}"
    assert rejected / CHECKS <= 0.07, f"false positives {rejected / CHECKS:.1%}"


def test_counting_pairs_as_independent_fails_the_same_simulation(null_checks):
    """The same checks read pair by pair (a Wilson interval over pairs, a Wilcoxon test over pairs)
    cover 50 % far less often and reject far more often: the simulation tells the two apart."""
    covered = rejected = 0
    for ids, proposed, control in null_checks:
        wins = int(np.sum(proposed > control))
        ci = binomtest(wins, len(proposed)).proportion_ci(method="wilson")
        covered += ci.low <= 0.5 <= ci.high
        rejected += wilcoxon(proposed - control, alternative="greater", zero_method="zsplit").pvalue < 0.05
    assert covered / CHECKS < 0.88, f"coverage {covered / CHECKS:.1%}"
    assert rejected / CHECKS > 0.10, f"false positives {rejected / CHECKS:.1%}"


def test_ties_count_half():
    assert tie_half([2.0, 1.0, 0.0], [1.0, 1.0, 1.0]).tolist() == [1.0, 0.5, 0.0]
    c = compare_by_proposal([0, 0, 1, 1], [1.0, 1.0, 3.0, 3.0], [1.0, 0.0, 1.0, 5.0])
    assert c.wins == 2.5 and c.pairs == 4 and c.win_rate == pytest.approx(0.625)


def test_compare_by_proposal_is_scipy_over_proposals():
    """With equal pairs per proposal, the interval is scipy's BCa bootstrap of the per-proposal win
    shares and the p-value scipy's Wilcoxon test of the per-proposal mean differences."""
    rng = np.random.default_rng(3)
    ids = np.repeat(np.arange(9), 4)
    proposed = np.repeat(rng.normal(size=9), 4) + 0.3
    control = rng.normal(size=36)
    c = compare_by_proposal(ids, proposed, control, seed=5)
    shares = tie_half(proposed, control).reshape(9, 4).mean(axis=1)
    ci = bootstrap((shares,), np.mean, n_resamples=BOOTSTRAP, method="BCa", rng=np.random.default_rng(5)).confidence_interval
    assert (c.win_rate_interval.low, c.win_rate_interval.high) == pytest.approx((ci.low, ci.high))
    assert c.win_rate == pytest.approx(shares.mean())
    means = (proposed - control).reshape(9, 4).mean(axis=1)
    assert c.p_value == pytest.approx(wilcoxon(means, alternative="greater").pvalue)
    assert c.median_difference == pytest.approx(np.median(proposed - control))
    low, high = c.median_difference_interval.low, c.median_difference_interval.high
    assert low < c.median_difference < high
    assert c.ratio is None if c.control_mean <= 0 else c.ratio == pytest.approx(proposed.mean() / control.mean())


def test_the_ratio_is_none_without_a_positive_control_mean_and_nothing_is_none_to_test():
    c = compare_by_proposal([0, 1, 2], [1.0, 2.0, 3.0], [-1.0, 0.0, 1.0])
    assert c.control_mean == 0.0 and c.ratio is None and c.median_difference == 2.0
    same = compare_by_proposal([0, 1, 2], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert same.p_value is None and same.win_rate == 0.5
    assert same.win_rate_interval.low is None  # no spread between proposals: no interval to speak of
    assert compare_by_proposal([0, 0], [1.0, 1.0], [0.0, 2.0]).win_rate_interval.low is None  # one proposal


@pytest.mark.filterwarnings("ignore::scipy.stats.ConstantInputWarning")
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=2, max_size=12))
def test_row_statistics_are_scipys_with_ties(pairs):
    x, y = np.array(pairs, dtype=np.float64).T
    tau, rho = kendalltau(x, y, variant="b").statistic, spearmanr(x, y).statistic
    got_tau, got_rho = kendall_tau_b_rows(x[None], y[None])[0], spearman_rows(x[None], y[None])[0]
    for expected, got in ((tau, got_tau), (rho, got_rho)):
        assert (math.isnan(expected) and math.isnan(got)) or got == pytest.approx(expected, abs=1e-12)


def test_within_graph_agreement_pools_graphs_with_weights_n_minus_1():
    rng = np.random.default_rng(0)
    sizes = {"a": 6, "b": 3, "c": 2}  # c has too few designs: skipped and counted
    graphs = [g for g, n in sizes.items() for _ in range(n)]
    x = rng.normal(size=len(graphs))
    y = x + rng.normal(size=len(graphs))
    r = within_graph_agreement(graphs, x, y)
    g = np.asarray(graphs)
    tau = {k: kendalltau(x[g == k], y[g == k]).statistic for k in ("a", "b")}
    rho = {k: spearmanr(x[g == k], y[g == k]).statistic for k in ("a", "b")}
    assert r.kendall_tau_b == pytest.approx((5 * tau["a"] + 2 * tau["b"]) / 7)
    assert r.spearman == pytest.approx((5 * rho["a"] + 2 * rho["b"]) / 7)
    assert (r.graphs, r.graphs_skipped, r.designs) == (2, 1, 9)
    assert r.kendall_tau_b_interval.low <= r.kendall_tau_b <= r.kendall_tau_b_interval.high
    assert r.to_json()["weighting"] == "n_g - 1"


def test_within_graph_agreement_reads_tau_not_the_mean_of_groups_of_three():
    """Over graphs of 7 designs with bivariate-normal (score, achieved) at r = 0.6, the pooled τ-b
    estimates Kendall's τ, 2/π asin r = 0.41, and the pooled Spearman the expected Spearman of 7
    points, 6/(π (n + 1)) (asin r + (n − 2) asin(r/2)) = 0.52 (Moran 1948): each its own statistic."""
    rng = np.random.default_rng(1)
    graphs = np.repeat(np.arange(300).astype(str), 7)
    x = rng.normal(size=len(graphs))
    y = 0.6 * x + 0.8 * rng.normal(size=len(graphs))
    r = within_graph_agreement(graphs, x, y)
    assert r.kendall_tau_b == pytest.approx(2 / np.pi * np.arcsin(0.6), abs=0.025)
    assert r.spearman == pytest.approx(6 / (np.pi * 8) * (np.arcsin(0.6) + 5 * np.arcsin(0.3)), abs=0.025)


def test_the_two_stage_interval_narrows_with_graphs_and_has_none_without_spread():
    rng = np.random.default_rng(2)

    def width(n_graphs: int) -> float:
        graphs = np.repeat(np.arange(n_graphs).astype(str), 5)
        x = rng.normal(size=len(graphs))
        r = within_graph_agreement(graphs, x, x + rng.normal(size=len(graphs)))
        return r.kendall_tau_b_interval.high - r.kendall_tau_b_interval.low

    assert width(40) < width(4)
    flat = within_graph_agreement(["a"] * 4, [1.0, 1.0, 1.0, 1.0], [1.0, 2.0, 3.0, 4.0])
    assert flat.kendall_tau_b is None and flat.graphs == 0 and flat.graphs_skipped == 1
    assert flat.kendall_tau_b_interval.low is None


def test_overall_rank_correlation_is_spearman_over_every_design():
    rng = np.random.default_rng(4)
    graphs = np.repeat(["a", "b", "c"], 5)
    x = rng.normal(size=15)
    y = x + rng.normal(size=15)
    rho, interval = overall_rank_correlation(graphs, x, y)
    assert rho == pytest.approx(spearmanr(x, y).statistic)
    assert interval.low <= rho <= interval.high
    assert overall_rank_correlation(["a", "a"], [1.0, 2.0], [1.0, 2.0])[0] is None


def test_verify_results_gives_each_arm_its_statistics_and_one_rank_over_distinct_designs(tmp_path):
    """Three proposals (two of hc2 sharing their controls), a uniform and a near-data arm, two
    seeds: each arm is compared by proposal on its own pairs, the top level is the first arm's,
    and the rank counts every distinct scored design once."""
    from sgmorph.design.verify import Budget, Entry, VerifyPlan, verify_results

    def entry(arm, pair, graph, x, source):
        return Entry(arm, pair, graph, (x, x), x, source)

    entries = []
    for pair, (graph, proposal) in enumerate((("hc2", 0.9), ("hc2", 0.8), ("hc3", 0.7))):
        entries.append(entry("proposed", pair, graph, proposal, "proposal"))
        entries += [entry("control", pair, graph, 0.1, "uniform"), entry("control", pair, graph, 0.2, "uniform"),
                    entry("control", pair, graph, 0.5, "near-data")]
    plan = VerifyPlan(str(tmp_path), "halfcheetah", "m", "p", tuple(entries), (0, 1), 2, 0, Budget(),
                      {"hc2": "body-hc2", "hc3": "body-hc3"})
    # achieved = the design's value, plus 0.01 for seed 1: proposals beat every uniform control,
    # and tie the near-data one of hc3 on seed 0 when it achieves 0.7 there
    done = {plan.key(e, s): {"achieved": (0.7 if e.morphology == "hc3" and e.source == "near-data"
                                                              and s == 0 else e.design[0]) + 0.01 * s}
            for e in entries for s in (0, 1)}
    result = verify_results(plan, done)
    assert list(result["arms"]) == ["uniform", "near-data"]
    uniform, near = result["arms"]["uniform"], result["arms"]["near-data"]
    assert (uniform["pairs"], uniform["wins"], near["pairs"], near["wins"]) == (12, 12.0, 6, 5.5)
    assert all(result[k] == v for k, v in uniform.items())
    assert {d["source"] for d in result["designs"]} == {"proposal", "uniform", "near-data"}
    rank = result["rank"]
    assert (rank["graphs"], rank["designs"], rank["graphs_skipped"]) == (2, 9, 0)  # hc2: 2 proposals + 3 controls
    assert rank["kendall_tau_b"] == pytest.approx(1.0)  # score is the design, achieved follows it
