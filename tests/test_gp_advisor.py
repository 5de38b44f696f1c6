"""Advisors that learn from evaluated designs: the GP recovers a known smooth landscape, no
label scores its own design, labels are a view of the store's real evaluation episodes (from
verify's real trainings merged in), and `propose --advisor gp|hybrid|auto` on such a store."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import torch
from scipy.stats import spearmanr
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.config import LearningConfig
from sgmorph.design.gp import AUTO_LABELS, MIN_LABELS, auto_advisor, fit_labels, held_out_scores
from sgmorph.design.learned import FEW_DESIGNS, candidate_designs, measured
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.training import Budget, TrainingJob, body_hash, train_and_evaluate
from sgmorph.measures import evaluation_return
from sgmorph.morphology import load_family
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import save_model
from sgmorph.store import Store
from sgmorph.store.merge import merge
from sgmorph_cli.app import app

TINY = ["--particles", "4", "--pso-iters", "2", "--start-states", "4"]
BUDGET = Budget(episodes=1, updates=1, max_steps=8, eval_episodes=2)
SCHEMA = json.loads((Path(__file__).parents[1] / "schemas" / "cli" / "propose.schema.json").read_text())


def landscape(unit: np.ndarray) -> np.ndarray:
    """A smooth function on [-1, 1]^2 with one interior maximum near (0.4, -0.3)."""
    return np.exp(-2.0 * ((unit[:, 0] - 0.4) ** 2 + (unit[:, 1] + 0.3) ** 2)) + 0.3 * np.sin(2.0 * unit[:, 0])


def test_the_gp_recovers_a_smooth_landscape_and_its_batch_is_near_the_top(one_torch_thread):
    rng = np.random.default_rng(0)
    x, held_out = rng.uniform(-1, 1, (25, 2)), rng.uniform(-1, 1, (300, 2))
    model = fit_labels(x, landscape(x) + 0.01 * rng.normal(size=25), seed=0)
    mean, sd = model.predict(held_out)
    truth = landscape(held_out)
    assert spearmanr(mean, truth).statistic > 0.95
    assert truth[np.argmax(mean)] >= np.quantile(truth, 0.98)  # its best held-out point is among the best
    assert np.all(sd > 0) and mean.mean() == pytest.approx(truth.mean(), abs=0.1)  # in the labels' units
    chosen, _ = model.propose(held_out, q=3, seed=0)
    assert len(set(chosen.tolist())) == 3 and np.all(truth[chosen] >= np.quantile(truth, 0.9))
    again, _ = model.propose(held_out, q=3, seed=0)
    assert again.tolist() == chosen.tolist()  # seeded


def test_hybrid_follows_the_critic_away_from_labels_and_the_labels_near_them(one_torch_thread):
    rng = np.random.default_rng(1)
    critic = landscape  # a critic that ranks right
    corner = rng.uniform(0.6, 1.0, (4, 2))  # labels only in one corner
    model = fit_labels(corner, landscape(corner), critic(corner), seed=0)
    far = rng.uniform(-1, 0, (200, 2))
    mean, _ = model.predict(far, critic(far))
    assert spearmanr(mean, landscape(far)).statistic > 0.9  # the critic fills in where no label is
    plain, _ = fit_labels(corner, landscape(corner), seed=0).predict(far)
    assert np.ptp(plain) < 0.1 * np.ptp(mean)  # the GP alone knows nothing there: its prior mean
    # a critic that ranks backwards, against many labels: the labels win
    x = rng.uniform(-1, 1, (30, 2))
    wrong = fit_labels(x, landscape(x), -landscape(x), seed=0)
    test = rng.uniform(-1, 1, (200, 2))
    mean, _ = wrong.predict(test, -landscape(test))
    assert spearmanr(mean, landscape(test)).statistic > 0.8


@pytest.mark.parametrize("advisor", ["gp", "hybrid"])
def test_no_label_scores_its_own_design(advisor, one_torch_thread):
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (6, 2))
    y = landscape(x)
    scores = held_out_scores(advisor, x, y, n_labels=5, seed=0, score_fn=landscape)  # each with all the others
    assert held_out_scores(advisor, x, y, n_labels=5, seed=0, score_fn=landscape).tolist() == scores.tolist()
    for i in (0, 2, 4):
        moved = y.copy()
        moved[i] += 100.0  # its own label, far off: its score must not see it
        rescored = held_out_scores(advisor, x, moved, n_labels=5, seed=0, score_fn=landscape)
        assert rescored[i] == scores[i]
        assert np.all(np.delete(rescored != scores, i))  # every other design is scored with it
    with pytest.raises(ValueError, match="n_labels must be 2 to 5"):
        held_out_scores(advisor, x, y, n_labels=6, seed=0, score_fn=landscape)


def test_q_and_auto_in_the_held_out_scorer():
    x = np.random.default_rng(3).uniform(-1, 1, (6, 2))
    assert held_out_scores("q", x, landscape(x), 3, 0, score_fn=landscape).tolist() == landscape(x).tolist()
    assert auto_advisor(0) == "q" and auto_advisor(AUTO_LABELS["hybrid"]) == "hybrid"
    assert auto_advisor(AUTO_LABELS["gp"]) == "gp" and auto_advisor(MIN_LABELS - 1) == "q"
    below = AUTO_LABELS["hybrid"] - 1
    assert held_out_scores("auto", x, landscape(x), below, 0, score_fn=landscape).tolist() == landscape(x).tolist()


def test_candidates_keep_inside_the_trust_region():
    m = load_family("halfcheetah").morphology("hc3b")
    stored = m.design_space.sample(3, seed=0)
    raw = candidate_designs(PinnedSpace(m.design_space, {}), stored, 200, 0.1, seed=0)
    unit, known = m.design_space.normalise(raw), m.design_space.normalise(stored)
    distance = np.sqrt(((unit[:, None] - known[None]) ** 2).mean(axis=-1)).min(axis=1)
    assert raw.shape == (200, 3) and distance.max() <= 0.1 + 1e-9
    pinned = candidate_designs(PinnedSpace(m.design_space, {"bshin.length": 0.3}), stored, 50, 0.1, seed=0)
    assert np.all(pinned[:, m.design_space.names.index("bshin.length")] == 0.3)


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store of hc2 and hc3b: random training episodes of 4 designs each, verify's real
    trainings of 3 of them per graph merged in (their evaluation episodes are labels), and a
    fresh generalist."""
    root = tmp_path_factory.mktemp("labels") / "store"
    store = Store(root)
    fam = load_family("halfcheetah")
    jobs = []
    for mid in ("hc2", "hc3b"):
        m = fam.morphology(mid)
        for k, design in enumerate(m.design_space.sample(4, seed=len(mid))):
            collect(store, m, design, episodes=2, policy=RandomPolicy(m.dof, seed=k), seed=10 * k, max_steps=8)
            if k < 3:
                jobs.append(TrainingJob(str(root.parent / "jobs"), str(root), "halfcheetah", mid, body_hash(m),
                                        tuple(float(v) for v in design), 0, BUDGET))
    torch.set_num_threads(1)
    for job in jobs:
        train_and_evaluate(job)
    merge([Path(j.folder) / j.key for j in jobs], store)
    torch.manual_seed(0)
    save_model(Store(root), "generalist", Generalist(1), {"family": "halfcheetah", "morphologies": ["hc2", "hc3b"]},
               LearningConfig())
    return root


def test_labels_are_the_evaluation_episodes_with_their_budget(labelled):
    store = Store(labelled)
    labels = store.labels("halfcheetah")
    assert [r["morphology"] for r in labels].count("hc2") == 3 and len(labels) == 6
    for r in labels:
        returns = [e["return"] for e in store.query(
            "SELECT \"return\" FROM episodes WHERE design_id = '%s' AND provenance LIKE '%%evaluation%%'" % r["design_id"])]
        assert r["evaluation_return"] == pytest.approx(evaluation_return(returns)) and r["evaluations"] == 2
        assert r["budget"] == asdict(BUDGET) and r["kind"] == "evaluation"
    assert store.query("SELECT count(*) AS n FROM labels")[0]["n"] == 6  # a view a user can query
    with_training = store.labels("halfcheetah", "hc2", training=True)
    extra = [r for r in with_training if r["kind"] == "training"]
    assert len(with_training) == 4 and len(extra) == 1  # the design verify did not train
    design = store.designs("halfcheetah", "hc2")
    assert extra[0]["evaluation_return"] == next(d["best_return"] for d in design if d["design_id"] == extra[0]["design_id"])


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.parametrize("advisor", ["gp", "hybrid", "auto"])
def test_propose_with_a_learned_advisor(labelled, advisor):
    code, out, err = invoke("propose", "--advisor", advisor, "--top", "2", "--json", "--store", str(labelled), *TINY)
    assert code == 0, err
    rows = json.loads(out)
    jsonschema.validate(rows, SCHEMA)
    used = {"gp": "gp", "hybrid": "hybrid", "auto": auto_advisor(3)}[advisor]
    info = rows[0]["advisor"]
    assert info["requested"] == advisor and info["used"] == used
    assert {g["morphology"]: (g["designs"], g["labels"]) for g in info["graphs"]} == {"hc2": (4, 3), "hc3b": (4, 3)}
    # 3 labels per graph: enough for hybrid, too few for gp; 4 stored designs: too few for q
    enough = 4 >= FEW_DESIGNS if used == "q" else 3 >= AUTO_LABELS[used]
    assert info["enough_data"] is enough
    assert info["note"] is None if enough else "`sgmorph verify --keep`" in info["note"]
    assert info["measured"] == measured(used, 4 if used == "q" else 3)  # the benchmark's row for this much data
    store = Store(labelled)
    fam = load_family("halfcheetah")
    for r in rows:
        m = fam.morphology(r["morphology"])
        stored = m.design_space.normalise(np.array([d["design"] for d in store.designs("halfcheetah", m.id)]))
        distance = np.sqrt(((m.design_space.normalise(np.array(r["design"])) - stored) ** 2).mean(axis=1)).min()
        assert distance <= 0.25 + 1e-9  # inside the default trust region
    code, out, _ = invoke("propose", "--advisor", advisor, "--store", str(labelled), *TINY)
    assert code == 0 and f"advisor {used}" in out and "hc2 4/3" in out and ("too little data" in out) is not enough


def test_a_gp_without_labels_is_one_line_and_a_bad_advisor_a_usage_error(labelled, tmp_path):
    code, _, err = invoke("propose", "--advisor", "cubic", "--store", str(labelled), *TINY)
    assert code == 2 and "--advisor" in err
    bare = tmp_path / "bare"
    store = Store(bare)
    m = load_family("halfcheetah").morphology("hc2")
    collect(store, m, "random", episodes=2, policy=RandomPolicy(m.dof, seed=0), seed=0, max_steps=8)
    save_model(store, "generalist", Generalist(1), {"family": "halfcheetah", "morphologies": ["hc2"]}, LearningConfig())
    code, out, err = invoke("propose", "--advisor", "gp", "--store", str(bare), *TINY)
    assert code == 1 and "Traceback" not in err
    assert "--advisor gp needs at least 2 labels (evaluated designs) per graph; hc2 has 0" in err
    code, out, err = invoke("propose", "--advisor", "gp", "--training-labels", "--store", str(bare), *TINY)
    assert code == 1 and "hc2 has 1" in err  # one design: its training label alone
    code, out, err = invoke("propose", "--advisor", "auto", "--json", "--store", str(bare), *TINY)
    assert code == 0, err
    assert json.loads(out)[0]["advisor"]["used"] == "q"


def test_propose_quotes_the_benchmark_row_for_as_much_data_as_the_poorest_graph_has():
    assert measured("gp", 3)["per_graph"] == 2 and measured("gp", 100)["per_graph"] == 11
    assert measured("hybrid", 4)["kendall_tau_b"] == pytest.approx(0.17)
    assert measured("q", 2) is None and measured("gp", 1) is None  # nothing measured with that little
    assert measured("hybrid", 4)["rounds"]["near_data_win_rate"] == pytest.approx(0.82)  # the rounds' first round
    assert measured("hybrid", 100)["rounds"]["per_graph"] == 6 and measured("gp", 2)["rounds"] is None
