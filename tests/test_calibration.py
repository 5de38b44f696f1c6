"""The advisor's in-sample calibration on evaluation returns, and the statistics behind it and
behind `verify` (scipy.stats), on real stores."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import spearmanr

from sgmorph.collect import RandomPolicy, collect
from sgmorph.design.calibration import calibrate, rank_agreement, stored_evaluations
from sgmorph.measures import best_episodic_return, evaluation_return
from sgmorph.store.provenance import EVALUATION, PURPOSE_SQL
from sgmorph.design.stats import overall_rank_correlation, rank_correlation, within_graph_agreement
from sgmorph.morphology import load_family
from sgmorph.store import Store


@pytest.mark.filterwarnings("ignore::scipy.stats.ConstantInputWarning")
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=3, max_size=30))
def test_rank_correlation_is_scipys_with_ties(pairs):
    x, y = [float(a) for a, _ in pairs], [float(b) for _, b in pairs]
    expected = spearmanr(x, y).statistic
    got = rank_correlation(x, y)
    if math.isnan(expected):  # one side without spread
        assert got is None
    else:
        assert got == pytest.approx(expected, abs=1e-12)


def test_the_two_measures_are_what_their_names_say():
    assert evaluation_return([1.0, 2.0, 6.0]) == pytest.approx(3.0)
    assert best_episodic_return([1.0, 2.0, 6.0]) == 6.0
    with pytest.raises(ValueError):
        evaluation_return([])


def test_within_graph_rho_is_not_fooled_by_graph_offsets():
    """Scores that only order graphs (a better graph scores higher, designs within a graph in
    reverse) look good overall and are caught within graphs, and the verdict says weak."""
    rows = [{"morphology": g, "score": base + 0.1 * k, "achieved": 10 * base - k}
            for base, g in ((0.0, "hc2"), (1.0, "hc4")) for k in range(4)]
    c = rank_agreement(rows, min_episodes=1)
    assert c.spearman > 0.5
    assert c.spearman_within_graph == pytest.approx(-1.0)
    assert c.designs == 8 and c.graphs_within == 2
    assert c.within.kendall_tau_b == pytest.approx(-1.0)
    assert c.verdict == "weak" and "in-sample over 8" in c.note
    low, high = c.within.kendall_tau_b_interval.low, c.within.kendall_tau_b_interval.high
    assert low == pytest.approx(-1.0) and high == pytest.approx(-1.0)  # every resample is reversed too
    json = c.to_json()
    assert json["in_sample"] is True and json["spearman_interval"][0] < json["spearman_interval"][1]
    assert json["rank"]["kendall_tau_b"] == pytest.approx(-1.0) and json["rank"]["graphs"] == 2


def test_a_score_that_orders_designs_within_graphs_is_useful():
    rng = np.random.default_rng(0)
    rows = [{"morphology": g, "score": float(v + 0.05 * rng.normal()), "achieved": float(v)}
            for g in ("hc2", "hc3b") for v in rng.uniform(0, 5, 8)]
    c = rank_agreement(rows, min_episodes=1)
    assert c.within.kendall_tau_b > 0.8 and c.within.kendall_tau_b_interval.low > 0
    assert c.verdict == "useful"
    assert rank_agreement(rows[:3], min_episodes=1).verdict == "too few designs to tell"


def test_the_verdict_reads_kendalls_tau_against_its_own_bar():
    """The bar is τ-b 0.4 within graphs (with its interval above 0): 12 of 45 pairs out of order
    (τ-b 0.47) is useful; 15 (τ-b 0.33) is weak, though its Spearman ρ (0.58) passes 0.5."""
    def rows(order: list[int]) -> list[dict]:
        return [{"morphology": g, "score": float(s), "achieved": float(a)}
                for g in ("hc2", "hc3", "hc4", "hc5") for a, s in enumerate(order)]

    useful = rank_agreement(rows([3, 2, 1, 0, 7, 6, 5, 4, 8, 9]), 1)
    assert useful.within.kendall_tau_b == pytest.approx(21 / 45) and useful.verdict == "useful"
    weak = rank_agreement(rows([5, 4, 3, 2, 1, 0, 6, 7, 8, 9]), 1)
    assert weak.within.kendall_tau_b == pytest.approx(15 / 45) and weak.within.spearman > 0.5
    assert weak.verdict == "weak"


def test_overall_rank_correlation_covers_the_statistic_and_narrows_with_data():
    rng = np.random.default_rng(1)

    def width(n: int) -> float:
        x = rng.normal(size=n)
        y = x + rng.normal(size=n)
        rho, interval = overall_rank_correlation(["g"] * n, x, y)
        assert interval.low <= rho <= interval.high
        return interval.high - interval.low

    assert width(200) < width(12)


def test_within_graph_agreement_skips_small_graphs():
    graphs = ["a"] * 4 + ["b"] * 2
    x = [1.0, 2.0, 3.0, 4.0, 1.0, 2.0]
    y = [1.0, 2.0, 3.0, 4.0, 2.0, 1.0]
    r = within_graph_agreement(graphs, x, y)
    assert r.kendall_tau_b == pytest.approx(1.0) and r.spearman == pytest.approx(1.0)  # b has 2 designs
    assert (r.graphs, r.graphs_skipped, r.designs) == (1, 1, 4)


def test_calibrate_reads_evaluation_returns_from_a_real_store(tmp_path):
    """On a real store only evaluation episodes count: a design's training episodes are not its
    evaluation return, and a score that is the evaluation return itself gives ρ = 1."""
    store = Store(tmp_path / "store")
    m = load_family("halfcheetah").morphology("hc2")
    designs = m.design_space.sample(6, seed=0)
    for k, d in enumerate(designs):
        collect(store, m, d, episodes=2, policy=RandomPolicy(m.dof, seed=k), seed=k, max_steps=6)
        collect(store, m, d, episodes=2 if k else 1, policy=RandomPolicy(m.dof, seed=100 + k), seed=100 + k,
                max_steps=6, purpose=EVALUATION)
    rows = store.query(f'SELECT design_id, "return", {PURPOSE_SQL} AS purpose FROM episodes')
    evaluations: dict[str, list[float]] = {}
    for r in rows:
        if r["purpose"] == EVALUATION:
            evaluations.setdefault(r["design_id"], []).append(r["return"])
    by_design = {tuple(round(v, 6) for v in r["design"]): evaluation_return(evaluations[r["design_id"]])
                 for r in store.designs("halfcheetah", "hc2")}

    def oracle(morphology, x):
        return [by_design[tuple(round(v, 6) for v in d)] for d in x]

    stored = stored_evaluations(store, m, min_episodes=1)
    assert len(stored) == 6 and all(r["achieved"] == by_design[tuple(round(v, 6) for v in r["design"])] for r in stored)
    c = calibrate(store, [m], oracle, min_episodes=2)
    assert c.designs == 5  # the design with one evaluation episode does not count
    assert c.spearman == pytest.approx(1.0)
    assert c.spearman_within_graph == pytest.approx(1.0) and c.graphs_within == 1
    assert all(r["episodes"] >= 2 for r in c.rows)
