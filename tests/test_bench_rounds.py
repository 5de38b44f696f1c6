"""bench.rounds --pool: rounds on several benchmark stores pooled by proposal, against known answers."""

import json

import pytest

from bench.rounds import pooled


def bench_store(tmp_path, name, stored, near):
    """A benchmark folder with the labels of one graph, hc2: its stored, near-data and (one, at 0)
    uniform designs."""
    folder = tmp_path / name
    folder.mkdir()
    labels = ([{"morphology": "hc2", "kind": "stored", "achieved": a} for a in stored]
              + [{"morphology": "hc2", "kind": "near-data", "achieved": a} for a in near]
              + [{"morphology": "hc2", "kind": "uniform", "achieved": 0.0}])
    (folder / "labels.json").write_text(json.dumps({"labels": labels}))
    return folder


def finished_run(tmp_path, name, bench, gp, random):
    """A rounds.json of methods gp and random, one hc2 proposal a round with these returns."""
    def rows(achieved):
        return [{"round": r + 1, "trainings": r + 1, "achieved": [a], "best": max(achieved[: r + 1]),
                 "designs": [{"morphology": "hc2", "design": [0.5, 0.5]}]} for r, a in enumerate(achieved)]

    run = tmp_path / name
    run.mkdir()
    (run / "rounds.json").write_text(json.dumps({"bench": str(bench), "rounds": len(gp),
                                                  "methods": {"gp": rows(gp), "random": rows(random)}}))
    return run


def test_pooled_rounds_count_wins_by_proposal_over_stores_and_compare_with_random_and_the_best_stored(tmp_path):
    a = bench_store(tmp_path, "ba", stored=[1.0, 3.0], near=[1.0, 2.0])
    b = bench_store(tmp_path, "bb", stored=[2.0, 4.0], near=[5.0, 6.0])
    runs = [finished_run(tmp_path, "ra", a, gp=[2.5, 3.5], random=[1.0, 4.0]),
            finished_run(tmp_path, "rb", b, gp=[5.0, 3.0], random=[2.0, 2.0])]
    first, second = [row for row in pooled(runs) if row["method"] == "gp"]
    # round 1: store a's 2.5 beats both near-data designs, store b's 5.0 ties one and loses one
    assert first["near-data"]["pairs"] == 4 and first["near-data"]["wins"] == pytest.approx(2.5)
    assert first["best-stored"]["wins"] == pytest.approx(1.0)  # 2.5 < 3.0; 5.0 > 4.0
    assert first["best_over_random"] == pytest.approx([2.5 / 1.0, 5.0 / 2.0])
    assert first["ahead_of_best_stored"] == [1, 2] and first["ahead_of_best_stored_interval"] == [0.0, 1.0]
    assert first["uniform"]["win_rate"] == 1.0
    # round 2: the best so far counts all rounds' designs of a graph, the wins this round's
    assert second["best"] == [3.5, 5.0] and second["best_over_random"] == pytest.approx([3.5 / 4.0, 5.0 / 2.0])
    assert second["ahead_of_best_stored"] == [2, 2]
    assert second["near-data"]["wins"] == pytest.approx(2.0)  # 3.5 beats 1 and 2; 3.0 beats neither 5 nor 6
