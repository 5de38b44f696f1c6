"""The advisor's calibration: Spearman's ρ with ties, overall and within graphs, on real stores."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import spearmanr

from sgmorph.collect import RandomPolicy, collect
from sgmorph.design.calibration import calibrate, performance, rank_agreement, spearman
from sgmorph.morphology import load_family
from sgmorph.store import Store


@pytest.mark.filterwarnings("ignore::scipy.stats.ConstantInputWarning")
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=3, max_size=30))
def test_spearman_matches_scipy_with_ties(pairs):
    x, y = [float(a) for a, _ in pairs], [float(b) for _, b in pairs]
    expected = spearmanr(x, y).statistic
    got = spearman(x, y)
    if math.isnan(expected):  # one side without spread
        assert got is None
    else:
        assert got == pytest.approx(expected, abs=1e-12)


def test_spearman_needs_three_pairs():
    assert spearman([1.0, 2.0], [2.0, 1.0]) is None
    assert spearman([1.0, 2.0, 3.0], [3.0, 2.0, 1.0]) == pytest.approx(-1.0)


def test_within_graph_rho_is_not_fooled_by_graph_offsets():
    """Scores that only order graphs (a better graph scores higher, designs within a graph in
    reverse) look good overall and are caught within graphs."""
    rows = [{"morphology": g, "score": base + 0.1 * k, "performance": 10 * base - k}
            for base, g in ((0.0, "hc2"), (1.0, "hc4")) for k in range(4)]
    c = rank_agreement(rows, min_episodes=1)
    assert c.spearman > 0.5
    assert c.spearman_within_graph == pytest.approx(-1.0)
    assert c.designs == 8 and c.graphs_within == 2 and "over 8 stored designs" in c.note


def test_calibrate_reads_performance_from_a_real_store(tmp_path):
    """On a real store the score function sees every design with enough episodes, and a score
    that is the best return itself gives ρ = 1."""
    store = Store(tmp_path / "store")
    m = load_family("halfcheetah").morphology("hc2")
    designs = m.design_space.sample(5, seed=0)
    for k, d in enumerate(designs):
        collect(store, m, d, episodes=2 if k else 1, policy=RandomPolicy(m.dof, seed=k), seed=k, max_steps=6)
    best = {}
    for r in store.query('SELECT design_id, "return" FROM episodes'):
        best.setdefault(r["design_id"], []).append(r["return"])
    by_design = {tuple(round(v, 6) for v in r["design"]): performance(best[r["design_id"]])
                 for r in store.designs("halfcheetah", "hc2")}

    def oracle(morphology, x):
        return [by_design[tuple(round(v, 6) for v in d)] for d in x]

    c = calibrate(store, [m], oracle, min_episodes=2)
    assert c.designs == 4  # the design with one episode does not count
    assert c.spearman is None  # 4 designs: too few for the overall ρ
    assert c.spearman_within_graph == pytest.approx(1.0) and c.graphs_within == 1
    assert all(r["episodes"] >= 2 for r in c.rows)
