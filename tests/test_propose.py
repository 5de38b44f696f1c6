"""`propose` and the objective on a real store with a real (freshly initialised) generalist checkpoint."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.config import LearningConfig
from sgmorph.design.advisor import SearchSettings, propose
from sgmorph.design.generalist import find_generalist
from sgmorph.design.objective import Objective
from sgmorph.errors import AdvisorError
from sgmorph.morphology import load_family
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import load_generalist, model_folder, save_model
from sgmorph.store import Store
from sgmorph_cli.app import app

TINY = ["--particles", "6", "--pso-iters", "3", "--start-states", "8"]
GRAPHS = ("hc2", "hc3b")


@pytest.fixture(scope="module")
def stores(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """'data': episodes of hc2 (2 designs) and hc3b (1 design), no model; 'full': the same plus a generalist."""
    root = tmp_path_factory.mktemp("advisor") / "store"
    store = Store(root)
    fam = load_family("halfcheetah")
    for k, (mid, design) in enumerate([("hc2", "random"), ("hc2", [0.3, 0.5]), ("hc3b", "random")]):
        m = fam.morphology(mid)
        collect(store, m, design, episodes=3, policy=RandomPolicy(m.dof, seed=k), seed=10 * k, max_steps=4)
    data = root.parent / "data-only"
    shutil.copytree(root, data)
    torch.manual_seed(0)
    save_model(Store(root), "generalist", Generalist(1), {"family": "halfcheetah", "morphologies": list(GRAPHS)},
               LearningConfig())
    return {"data": data, "full": root}


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_objective_on_a_real_checkpoint_matches_the_generalist(stores):
    store = Store(stores["full"])
    m = load_family("halfcheetah").morphology("hc3b")
    gen, _ = load_generalist(model_folder(store, find_generalist(store, "halfcheetah", None)), morphology=m)
    s0_global, s0_nodes = store.start_states("halfcheetah", "hc3b")
    assert s0_global.shape == (3, 5)
    designs = m.design_space.sample(5, seed=0)
    values = Objective(gen, m, s0_global, s0_nodes, chunk_transitions=4).evaluate(designs)
    with torch.no_grad():  # reference: every (design, start state) pair in one unchunked pass
        batch = GraphBatch.from_design_grid(m.graph, design_features(m.design_space, designs), s0_global.float(), s0_nodes.float())
        mean, _ = gen.policy(batch)
        per_pair = gen.q(batch, torch.tanh(mean)).reshape(len(designs), -1)  # [P, K], min of twins
    np.testing.assert_allclose(values.score, per_pair.mean(dim=1).numpy(), rtol=1e-5, atol=1e-6)
    with torch.no_grad():  # the twin gap max_k Q_k - min_k Q_k of two heads, from their mean and min
        twin_gap = 2 * (gen.q(batch, torch.tanh(mean), reduce="mean") - gen.q(batch, torch.tanh(mean)))
    np.testing.assert_allclose(values.uncertainty, twin_gap.reshape(len(designs), -1).mean(dim=1).numpy(),
                               rtol=1e-5, atol=1e-6)
    assert len(set(np.round(values.score, 7))) == 5  # the design changes the value
    low = Objective(gen, m, s0_global, s0_nodes, precision="bfloat16").evaluate(designs)
    np.testing.assert_allclose(low.score, values.score, atol=2e-3)
    with pytest.raises(AdvisorError, match="precision"):
        Objective(gen, m, s0_global, s0_nodes, precision="float16")


def test_propose_json_matches_design_md(stores):
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "2", "--json", "--store", str(stores["full"]), *TINY)
    assert code == 0, err
    rows = json.loads(out)
    assert [r["rank"] for r in rows] == [1, 2]
    assert [r["score"] for r in rows] == sorted((r["score"] for r in rows), reverse=True)
    store = Store(stores["full"])
    model_id = store.models()[-1]["model_id"]
    experience = {r["morphology"]: r for r in store.morphologies("halfcheetah")}
    for r in rows:
        m = load_family("halfcheetah").morphology(r["morphology"])
        assert {"rank", "env", "morphology", "dof", "design", "params", "score", "uncertainty", "experience",
                "model", "selected"} <= set(r)
        assert r["env"] == "halfcheetah" and r["dof"] == m.dof and r["model"] == model_id
        assert list(r["params"]) == m.design_space.names and list(r["params"].values()) == r["design"]
        m.validate_design(r["design"])
        assert r["experience"] == {"episodes": experience[m.id]["episodes"], "designs": experience[m.id]["designs"]}
        assert isinstance(r["score"], float) and r["uncertainty"] >= 0
    assert {r["morphology"] for r in rows} == set(GRAPHS)
    assert [r["selected"] for r in rows] == [True, False]
    recorded = store.query("SELECT rank, morphology, score, model_id FROM proposals ORDER BY created_at, rank")
    assert [(p["rank"], p["morphology"], p["model_id"]) for p in recorded[-2:]] == [
        (r["rank"], r["morphology"], model_id) for r in rows
    ]


def test_propose_is_seeded_and_table_output(stores):
    args = ("propose", "--env", "halfcheetah", "--top", "1", "--json", "--store", str(stores["full"]), *TINY)
    first, again = json.loads(invoke(*args)[1]), json.loads(invoke(*args)[1])
    assert first[0]["proposal_set"] != again[0]["proposal_set"]  # each run is recorded as its own set
    assert [{k: v for k, v in r.items() if k != "proposal_set"} for r in first] == [
        {k: v for k, v in r.items() if k != "proposal_set"} for r in again]
    code, out, _ = invoke("propose", "--top", "2", "--store", str(stores["full"]), *TINY)  # family of the model
    assert code == 0 and "hc2" in out and "hc3b" in out and "1*" in out and "bthigh.length=" in out


def test_fix_is_respected(stores):
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "2", "--json", "--fix", "bthigh.length=0.4",
                            "--fix", "bshin.length=0.21", "--store", str(stores["full"]), *TINY)
    assert code == 0, err
    rows = {r["morphology"]: r for r in json.loads(out)}
    assert rows["hc2"]["params"]["bthigh.length"] == 0.4 and rows["hc3b"]["params"]["bthigh.length"] == 0.4
    assert rows["hc3b"]["params"]["bshin.length"] == 0.21  # hc2 has no bshin: the pin does not apply there


def test_rank_selection_marks_one_row(stores):
    code, out, _ = invoke("propose", "--env", "halfcheetah", "--top", "2", "--json", "--select", "rank",
                          "--seed", "3", "--store", str(stores["full"]), *TINY)
    assert code == 0 and sum(r["selected"] for r in json.loads(out)) == 1


@pytest.mark.parametrize(
    ("which", "extra", "message"),
    [
        ("data", [], "no generalist"),
        ("full", ["--graphs", "hc4"], "no start states for halfcheetah/hc4"),
        ("full", ["--fix", "tail.length=0.3"], "--fix tail.length"),
        ("full", ["--fix", "bthigh.length=9"], "outside"),
        ("full", ["--model", "nope"], "no model 'nope'"),
    ],
)
def test_propose_errors_are_one_line_and_exit_1(stores, which, extra, message):
    code, out, err = invoke("propose", "--env", "halfcheetah", "--store", str(stores[which]), *TINY, *extra)
    assert code == 1
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_propose_on_an_empty_store_is_an_error(tmp_path):
    (tmp_path / "empty").mkdir()
    code, _, err = invoke("propose", "--store", str(tmp_path / "empty"), *TINY)
    assert code == 1 and "no generalist" in err


def test_propose_without_recording_writes_nothing(stores):
    store = Store(stores["full"])
    before = len(store.query("SELECT * FROM proposals"))
    proposal = propose(store, "halfcheetah", top=2, settings=SearchSettings(particles=4, pso_iters=2, start_states=4),
                       record=False)
    assert proposal.proposal_set is None and [c.morphology.id for c in proposal.ranking] != []
    assert len(Store(stores["full"]).query("SELECT * FROM proposals")) == before


def test_propose_reports_its_calibration_and_says_when_it_means_nothing(stores):
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "2", "--json", "--min-episodes", "2",
                            "--store", str(stores["full"]), *TINY)
    assert code == 0, err
    (first, *_) = rows = json.loads(out)
    calibration = first["calibration"]
    assert all(r["calibration"] == calibration for r in rows)
    # the stored designs have training episodes only: no evaluation return to calibrate against
    assert calibration["in_sample"] is True and calibration["designs"] == 0 and calibration["min_episodes"] == 2
    assert calibration["spearman"] is None and calibration["spearman_within_graph"] is None
    assert calibration["spearman_interval"] == [None, None] and calibration["verdict"] == "too few designs to tell"
    assert "no stored design has evaluation episodes" in calibration["note"] and calibration["verify"] is None
    # a generalist of 0 updates is far from converged, and says so with what to do
    assert first["generalist"]["convergence"]["converged"] is False
    code, out, err = invoke("propose", "--env", "halfcheetah", "--store", str(stores["full"]), *TINY)
    assert code == 0 and "calibration (in-sample): Spearman" in out and "not verified" in out
    assert "critic is about 0% converged" in err and "--resume --iterations" in err


def test_all_pinned_propose_scores_the_pinned_design_like_score(stores):
    pins = ["--fix", "bthigh.length=0.3", "--fix", "fthigh.length=0.5"]
    code, out, err = invoke("propose", "--graphs", "hc2", "--json", *pins, "--store", str(stores["full"]), *TINY)
    assert code == 0, err
    (row,) = json.loads(out)
    assert row["design"] == [0.3, 0.5]
    code, out, err = invoke("score", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3,0.5",
                            "--design", "0.5,0.3", "--json", "--start-states", "8", "--store", str(stores["full"]))
    assert code == 0, err
    scored = json.loads(out)
    assert [r["design"] for r in scored] == [[0.3, 0.5], [0.5, 0.3]]
    assert scored[0]["score"] == pytest.approx(row["score"], rel=1e-6)
    assert scored[0]["score"] != pytest.approx(scored[1]["score"], abs=1e-6)  # the two thighs differ
    support = scored[0]["support"]
    assert support["designs"] == 2 and support["episodes"] == 6
    assert support["nearest"]["distance"] == pytest.approx(0.0, abs=1e-9) and support["nearest"]["episodes"] == 3
    assert scored[1]["support"]["nearest"]["distance"] > 0.1
    code, out, _ = invoke("score", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3,0.5",
                          "--store", str(stores["full"]))
    assert code == 0 and "advisor's score" in out and "bthigh.length=0.300" in out


@pytest.mark.parametrize(
    ("extra", "code", "message"),
    [
        (["--morphology", "hc2", "--design", "0.3"], 1, "design has 1 values"),
        (["--morphology", "hc2", "--design", "0.3,0.9"], 1, "outside"),
        (["--morphology", "hc4", "--design", "0.3,0.3,0.3,0.3"], 1, "no start states for halfcheetah/hc4"),
        (["--morphology", "hc2", "--design", "random"], 2, "not 'random'"),
        (["--morphology", "hc2", "--design", "0.3,x"], 2, "comma-separated numbers"),
        (["--morphology", "hc2", "--design", "0.3,0.3", "--states", "middle"], 2, "--states"),
        (["--morphology", "hc2", "--design", "0.3,0.3", "--env", "nope"], 1, "unknown family 'nope'"),
    ],
)
def test_score_errors_are_one_line(stores, extra, code, message):
    got, _, err = invoke("score", "--env", "halfcheetah", "--store", str(stores["full"]), *extra)
    assert got == code and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_pinned_search_ends_inside_the_region_and_beats_the_nearest_stored_design(stores):
    """The trust region counts the free parameters only: a pin far from every stored design does
    not push the whole swarm outside it, so the search improves on the nearest stored design
    (its free parameters with the pin) instead of copying it."""
    from sgmorph.design.advisor import optimise_pool, pool_objectives
    from sgmorph.design.pinning import PinnedSpace
    from sgmorph.design.region import nearest_distance

    store = Store(stores["full"])
    m = load_family("halfcheetah").morphology("hc3b")
    gen, _ = load_generalist(model_folder(store, find_generalist(store, "halfcheetah", None)), morphology=m)
    settings = SearchSettings(particles=16, pso_iters=20, start_states=8, precision="float32")
    (objective,) = pool_objectives(gen, store, [m], settings)
    stored = np.array([r["design"] for r in store.designs("halfcheetah", "hc3b")])
    far = 0.2 if stored[:, 0].mean() > 0.4 else 0.6  # the bound farther from the stored bthigh lengths
    pins = {"bthigh.length": far}
    (best,) = optimise_pool([objective], store, pins, settings)
    pinned = PinnedSpace(m.design_space, pins)
    free_distance, nearest = nearest_distance(m.design_space, best.design[None], stored, pinned.free)
    assert best.design[0] == far and free_distance[0] <= settings.trust_radius + 1e-9
    copied = pinned.designs(pinned.unit(stored[nearest]))  # the nearest stored design, pinned
    baseline = float(objective(copied)[0])
    assert best.score - baseline > 0.01 * abs(baseline)  # a move within the region, not a copy
