"""Ranking and selection: greedy, or p(r) ∝ log(k+2) - log(r) (a chi-square test over many draws)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sgmorph.design.selection import rank_order, rank_selection_probabilities, select_rank


def test_rank_order_is_best_first():
    assert rank_order([0.5, 2.0, -1.0, 1.0]) == [1, 3, 0, 2]


def test_probabilities_follow_the_formula():
    k = 7
    p = rank_selection_probabilities(k)
    f = np.log(k + 2) - np.log(np.arange(1, k + 1))
    np.testing.assert_allclose(p, f / f.sum())
    assert np.all(np.diff(p) < 0) and np.all(p > 0)


def draws(k: int, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    counts = np.zeros(k, dtype=np.int64)
    for _ in range(n):
        counts[select_rank(k, "rank", rng) - 1] += 1
    return counts


@pytest.mark.parametrize("k", [2, 7])
def test_rank_selection_frequencies_match(k):
    n = 20_000
    counts = draws(k, n, seed=k)
    expected = n * rank_selection_probabilities(k)
    assert stats.chisquare(counts, expected).pvalue > 1e-3


def test_the_chi_square_test_rejects_a_uniform_selection():
    k, n = 7, 20_000
    uniform = np.random.default_rng(0).multinomial(n, np.full(k, 1 / k))
    assert stats.chisquare(uniform, n * rank_selection_probabilities(k)).pvalue < 1e-3


def test_greedy_picks_the_best_and_rank_is_seeded():
    rng = np.random.default_rng(0)
    assert {select_rank(5, "greedy", rng) for _ in range(20)} == {1}
    assert np.array_equal(draws(5, 50, seed=1), draws(5, 50, seed=1))
    with pytest.raises(ValueError):
        select_rank(5, "best", rng)  # type: ignore[arg-type]
