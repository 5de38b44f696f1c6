"""The labelled-design benchmark's ranking row: known answers, and the labels' designs as planned."""

import numpy as np
import pytest
from scipy.stats import kendalltau

from bench.labelled import TRUST_RADIUS, plan
from bench.ranking import ranking_row
from sgmorph.morphology import load_family


def _labels(achieved_by_graph: dict[str, list[float]]) -> list[dict]:
    rows = []
    for graph, values in achieved_by_graph.items():
        for v in values:
            rows.append({"morphology": graph, "achieved": v, "early_return": -v, "late_return": v * 2})
    return rows


def test_a_perfect_score_ranks_at_one_with_no_regret_and_a_reversed_one_at_minus_one():
    labels = _labels({"a": [1.0, 2.0, 3.0, 4.0, 5.0], "b": [0.5, 0.1, 0.9, 0.3, 0.7]})
    truth = [r["achieved"] for r in labels]
    row = ranking_row(labels, truth)
    assert np.isclose(row["tau_return"], 1.0) and np.isclose(row["rho_return"], 1.0) and row["regret"] == 0.0
    assert np.isclose(row["tau_early"], -1.0) and np.isclose(row["tau_late"], 1.0)
    reversed_row = ranking_row(labels, [-v for v in truth])
    assert np.isclose(reversed_row["tau_return"], -1.0)
    low, high = reversed_row["regret_interval"]
    assert low <= reversed_row["regret"] <= high
    # the regret of a reversed score: each graph's best less its worst, averaged over graphs
    assert np.isclose(reversed_row["regret"], ((5 - 1) + (0.9 - 0.1)) / 2)


def test_the_pooled_tau_is_the_mean_of_each_graphs_tau_b_and_its_interval_holds_it():
    # every graph has 12 designs, so the n_g - 1 weights are equal
    rng = np.random.default_rng(3)
    labels = _labels({g: list(rng.normal(size=12)) for g in "abc"})
    score = [r["achieved"] + rng.normal(scale=1.0) for r in labels]
    row = ranking_row(labels, score)
    per_graph = []
    for g in "abc":
        idx = [i for i, r in enumerate(labels) if r["morphology"] == g]
        per_graph.append(kendalltau([score[i] for i in idx], [labels[i]["achieved"] for i in idx]).statistic)
    assert np.isclose(row["tau_return"], np.mean(per_graph))
    low, high = row["tau_return_interval"]
    assert low < row["tau_return"] < high


def test_the_benchmark_plans_distinct_designs_with_near_data_ones_inside_the_trust_radius():
    rows = plan(10, stored=4, uniform=4, near=4)
    family = load_family("halfcheetah")
    assert len(rows) == 12 * len(family.morphologies)
    assert len({(r["morphology"], tuple(r["design"])) for r in rows}) == len(rows)
    for m in family.morphologies:
        mine = [r for r in rows if r["morphology"] == m.id]
        stored = m.design_space.normalise(np.array([r["design"] for r in mine if r["kind"] == "stored"]))
        near = m.design_space.normalise(np.array([r["design"] for r in mine if r["kind"] == "near-data"]))
        rms = np.sqrt(np.mean((near[:, None] - stored[None]) ** 2, axis=-1)).min(axis=1)
        assert np.all(rms <= TRUST_RADIUS)
    assert plan(10, 4, 4, 4) == rows  # the same seed, the same benchmark
    assert plan(11, 4, 4, 4) != rows


def check_of(proposals, controls):
    """A verify --json output of one store: per graph its proposal's return and its near-data
    controls' returns, one seed."""
    designs = []
    for pair, (graph, mine) in enumerate(proposals.items()):
        designs.append({"arm": "proposed", "source": "proposal", "pair": pair, "seed": 0, "morphology": graph,
                        "achieved": mine})
        designs += [{"arm": "control", "source": "near-data", "pair": pair, "seed": 0, "morphology": graph,
                     "achieved": c} for c in controls[graph]]
    return {"controls_from": ["near-data"], "designs": designs}


def test_versus_compares_two_advisors_group_by_group_on_the_same_controls():
    from bench.advice import versus

    controls = {"hc2": [1.0, 2.0], "hc3b": [1.0, 3.0]}
    first = [check_of({"hc2": 2.5, "hc3b": 2.0}, controls)]   # beats 2 of 2, 1 of 2
    second = [check_of({"hc2": 1.5, "hc3b": 2.0}, controls)]  # beats 1 of 2, 1 of 2
    row = versus(first, second)["near-data"]
    assert row["groups"] == 2 and row["mean_difference"] == pytest.approx(0.25)
    assert row["first_ahead"] == 1 and row["second_ahead"] == 0
    assert row["interval"][0] <= 0.25 <= row["interval"][1] and row["interval"] == pytest.approx([0.0, 0.5])
    tie = versus([check_of({"hc2": 2.0}, {"hc2": [2.0]})], [check_of({"hc2": 0.0}, {"hc2": [2.0]})])
    assert tie["near-data"]["mean_difference"] == pytest.approx(0.5)  # a tie counts half
