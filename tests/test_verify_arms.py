"""verify's control arms (uniform, near-data, best-stored), the states it rescores proposals on,
which check `propose` shows, and `verify --keep`, on a real store, generalist and trainings."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from sgmorph.design.checks import VERIFY_DIR, latest_verify
from sgmorph.design.controls import parse_arms, uniform_designs
from sgmorph.design.region import nearest_distance
from sgmorph.design.verify import Budget, VerifyRequest, prepare
from sgmorph.morphology import load_family
from sgmorph.store import Store
from tests.test_verify import build_proposed, invoke

PROPOSE = ["--particles", "4", "--pso-iters", "2", "--start-states", "1"]
"""One state per graph: which of a graph's stored states is drawn changes the score."""
TINY = ["--controls", "1", "--seeds", "0", "--episodes", "2", "--updates", "2", "--max-steps", "8",
        "--eval-episodes", "2", "--workers", "1"]


@pytest.fixture(scope="module")
def proposed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """Two designs of hc2 and one of hc3b (3 episodes each), a generalist, a proposal set of both."""
    root = tmp_path_factory.mktemp("arms") / "store"
    return root, build_proposed(root, 3, PROPOSE)


def test_each_arm_draws_where_it_says_and_proposals_score_as_recorded(proposed):
    root, rows = proposed
    store = Store(root)
    plan = prepare(store, VerifyRequest(controls=2, seeds=[0]))
    fam = load_family("halfcheetah")
    assert plan.controls_from == ("uniform", "near-data", "best-stored")
    recorded = {r["morphology"]: r["score"] for r in rows}
    for pair in range(2):
        entries = [e for e in plan.entries if e.pair == pair]
        assert [e.source for e in entries] == ["proposal", "uniform", "uniform", "near-data", "near-data", "best-stored"]
        m = fam.morphology(entries[0].morphology)
        # verify scores the proposal on the states propose drew for its graph (seed + the graph's place)
        assert entries[0].score == pytest.approx(recorded[m.id], rel=1e-5, abs=1e-7)
        stored = store.designs("halfcheetah", m.id)
        known = np.array([r["design"] for r in stored])
        assert [e.design for e in entries[1:3]] == [tuple(d) for d in uniform_designs(m, 2, 0)]
        near = np.array([e.design for e in entries[3:5]])
        distance, _ = nearest_distance(m.design_space, near, known)
        assert np.all(distance <= 0.25 + 1e-9) and not np.allclose(near, known[:1])
        best = max(stored, key=lambda r: r["best_return"])  # no evaluation episodes: best training return
        assert entries[5].design == tuple(best["design"])
    assert {(b.morphology, b.ranked_by) for b in plan.best_stored} == {("hc2", "best_training_return"),
                                                                       ("hc3b", "best_training_return")}


def test_arms_parse_from_repeated_and_comma_lists_and_refuse_others(proposed):
    assert parse_arms(["best-stored,uniform", "uniform"]) == ("uniform", "best-stored")
    code, _, err = invoke("verify", "--store", str(proposed[0]), "--controls-from", "nearby", *TINY)
    assert code == 2 and "--controls-from takes uniform, near-data, best-stored" in err and "nearby" in err
    code, _, err = invoke("verify", "--store", str(proposed[0]), "--set", "graph_sac.alpha=0.1", *TINY)
    assert code == 1 and "only sac.* settings apply" in err and len(err.strip().splitlines()) == 1


def _check(root: Path, model: str, proposal_set: str | None, search: dict | None, name: str) -> None:
    (root / VERIFY_DIR).mkdir(parents=True, exist_ok=True)
    (root / VERIFY_DIR / f"{name}.json").write_text(json.dumps(
        {"verify_id": name, "model_id": model, "proposal_set": proposal_set, "search": search}))


def test_propose_shows_only_a_check_of_its_own_search(tmp_path):
    search = {"seed": 0, "particles": 80}
    store = Store(tmp_path / "s")
    _check(store.root, "g1", "p1", search, "v1")
    _check(store.root, "g1", None, search, "v2")  # a check of --design values
    _check(store.root, "g1", "p2", {"seed": 1, "particles": 80}, "v3")  # proposals searched otherwise
    _check(store.root, "g2", "p3", search, "v4")  # another generalist
    assert latest_verify(store, "g1", search)["verify_id"] == "v1"
    assert latest_verify(store, "g1", {"seed": 2}) is None


def test_verify_keep_adds_the_trainings_once_and_the_loop_goes_on(proposed, tmp_path):
    root = tmp_path / "store"
    shutil.copytree(proposed[0], root)
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "1", "--json", "--store", str(root), *PROPOSE)
    assert code == 0, err
    (row,) = json.loads(out)
    before = len(Store(root).query("SELECT * FROM episodes"))
    args = ("verify", "--keep", "--controls-from", "uniform", "--store", str(root), *TINY)
    code, out, err = invoke(*args, "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["controls_from"] == ["uniform"] and result["pairs"] == 1 and result["best_stored"] == []
    assert result["kept"]["episodes"] == 2 * (2 + 2)  # two trainings: training and evaluation episodes
    after = Store(root).query("SELECT * FROM episodes")
    assert len(after) == before + result["kept"]["episodes"]
    code, out, err = invoke(*args)
    assert code == 0, err
    assert "kept: 0 batches, 0 episodes" in out  # keeping twice adds nothing
    assert len(Store(root).query("SELECT * FROM episodes")) == len(after)
    # the proposal is still scored on the states propose drew, not on the kept ones
    plan = prepare(Store(root), VerifyRequest(controls=1, seeds=[0], budget=Budget(2, 2, 8, 2),
                                              controls_from=("uniform",)))
    assert plan.verify_id == result["verify_id"]
    assert plan.entries[0].score == pytest.approx(row["score"], rel=1e-5, abs=1e-7)
    # the kept trainings are evaluated designs now: they rank the best stored design (and are cached)
    code, out, err = invoke("verify", "--controls-from", "best-stored", "--store", str(root), *TINY)
    assert code == 0, err
    assert f"best-stored control of {row['morphology']}" in out and "ranked by evaluation return" in out
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "1", "--json", "--store", str(root), *PROPOSE)
    assert code == 0, err
    assert json.loads(out)[0]["calibration"]["verify"]["proposal_set"] == row["proposal_set"]


def test_the_advisor_does_not_import_verify():
    """verify imports the advisor (to score); the advisor reads checks from sgmorph.design.checks."""
    import subprocess
    import sys

    code = "import sys, sgmorph.design.advisor; sys.exit('sgmorph.design.verify' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
