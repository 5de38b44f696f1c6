"""Co-adaptation: the plan, a micro run of every method, the GNN prior and the predictor."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sgmorph.coadapt import METHODS, RunError, RunSpec, coadapt, load_spec, make_scale
from sgmorph.coadapt.loop import learning_config
from sgmorph.coadapt.plan import EPISODE_STRIDE, committed_episodes, cycle_at, generalist_start_cycle, num_cycles, open_run
from sgmorph.coadapt.policies import prior_update
from sgmorph.coadapt.predictor import best_returns, fit_predictor, rank_by_predictor
from sgmorph.morphology import get_morphology
from sgmorph.rl.replay import Batch
from sgmorph.rl.sac import Specialist

MICRO = dict(graphs=2, initial_episodes=1, episodes_per_design=2, cycles=2, max_steps=15, particles=4, pso_iters=1,
             start_states=2, checkpoint_every=1,
             learning={"sac.train_iters": 2, "graph_sac.iters_per_episode": 1, "distill.iterations": 4,
                       "distill.dataset_size": 64})
"""Even smaller than --scale tiny: a whole run in a few seconds."""


def micro(method: str, seed: int = 0, prior: float = 0.0, **changes: int) -> RunSpec:
    return RunSpec("halfcheetah", method, "tiny", make_scale("tiny", **{**MICRO, **changes}), seed, prior)


def test_plan_alternates_exploitation_and_exploration() -> None:
    spec = micro("sgmorph", cycles=6)
    kinds = [cycle_at(spec, i).kind for i in range(num_cycles(spec))]
    assert kinds == ["initial"] * 4 + ["exploit", "explore"] * 3
    assert [cycle_at(spec, i).morphology.id for i in range(4)] == ["hc2", "hc2", "hc3b", "hc3b"]
    assert {cycle_at(micro("random", cycles=6), i).kind for i in range(4, 10)} == {"explore"}
    assert cycle_at(spec, 4).design is None  # chosen by the advisor at run time


def test_plan_is_derived_from_the_seed() -> None:
    a, b, c = micro("sgmorph", seed=3), micro("no-transfer", seed=3), micro("sgmorph", seed=4)
    for i in (0, 3, 5):
        assert np.array_equal(cycle_at(a, i).design, cycle_at(b, i).design)  # same designs across methods
    assert not np.array_equal(cycle_at(a, 0).design, cycle_at(c, 0).design)
    seeds = sorted(cycle_at(a, i).seed for i in range(num_cycles(a)))
    assert min(np.diff(seeds)) >= EPISODE_STRIDE  # each cycle owns a range of reset seeds
    space = get_morphology("halfcheetah", "hc2").design_space
    assert np.all(cycle_at(a, 0).design >= space.low) and np.all(cycle_at(a, 0).design <= space.high)
    assert generalist_start_cycle(a) == 2  # 75 % of the 4 initial designs stored


def test_bad_settings_are_refused(tmp_path) -> None:
    with pytest.raises(RunError):
        micro("evolution")
    with pytest.raises(RunError):
        micro("random", prior=0.5)
    open_run(tmp_path, micro("sgmorph"))
    other = RunSpec("halfcheetah", "sgmorph", "tiny", make_scale("tiny", **MICRO), 0, 0.0)
    (tmp_path / other.run_id / "coadapt.json").write_text('{"run_id": "changed"}')
    with pytest.raises(RunError, match="other settings"):
        open_run(tmp_path, other)
    with pytest.raises(RunError, match="--precision must be one of"):
        RunSpec("halfcheetah", "sgmorph", "tiny", make_scale("tiny", **MICRO), 0, 0.0, "float16")
    with pytest.raises(RunError, match="--graphs 8: family 'halfcheetah' has 7 graphs"):
        micro("sgmorph", graphs=8)


def test_an_explicit_precision_names_its_own_run_and_reaches_the_updates(tmp_path) -> None:
    auto, exact = micro("sgmorph"), RunSpec("halfcheetah", "sgmorph", "tiny", make_scale("tiny", **MICRO), 0, 0.0, "float32")
    assert exact.run_id == auto.run_id + "-float32"
    assert "precision" not in auto.to_dict() and exact.to_dict()["precision"] == "float32"
    store = open_run(tmp_path, exact)
    assert json.loads((store.root / "coadapt.json").read_text())["precision"] == "float32"
    assert load_spec(store.root) == exact and load_spec(open_run(tmp_path, auto).root) == auto
    config = learning_config(exact.scale, exact.precision)
    assert config.sac.precision == config.graph_sac.precision == config.distill.precision == "float32"
    (store.root / "coadapt.json").write_text(json.dumps(auto.to_dict() | {"run_id": exact.run_id}))
    with pytest.raises(RunError, match=r"other settings \(precision\)"):
        open_run(tmp_path, exact)


@pytest.mark.parametrize("method", METHODS)
def test_micro_run_completes_for_every_method(tmp_path, method: str) -> None:
    spec = micro(method)
    result = coadapt(tmp_path, spec, threads=1)
    assert result["designs_built"] == num_cycles(spec) == 6
    assert result["episodes"] == 4 * 1 + 2 * 2
    assert [c["kind"] for c in result["cycles"]] == ["initial"] * 4 + (
        ["explore", "explore"] if method == "random" else ["exploit", "explore"])
    store = open_run(tmp_path, spec)
    policies = {r["policy"] for r in store.query("SELECT DISTINCT policy FROM episodes")}
    assert policies == ({"sac", "graph-sac"} if method == "gnn-only" else {"sac"})
    kinds = {r["kind"] for r in store.models()}
    assert kinds == {"random": {"specialist"}, "gnn-only": {"generalist"}}.get(method, {"specialist", "generalist"})
    if method != "random":  # the exploitation choice is recorded with its cycle
        rows = store.query("SELECT * FROM proposals")
        assert rows and sum('"selected": true' in r["extra"] for r in rows) == 1


def test_gnn_prior_run_uses_the_prior_policy(tmp_path) -> None:
    result = coadapt(tmp_path, micro("sgmorph", prior=1.0), threads=1)
    assert result["label"] == "sgmorph+prior1" and result["designs_built"] == 6
    store = open_run(tmp_path, micro("sgmorph", prior=1.0))
    policies = {r["policy"] for r in store.query("SELECT DISTINCT policy FROM episodes")}
    assert policies == {"sac", "sac+gnn-prior"}


def test_prior_update_pulls_the_specialist_towards_the_generalist() -> None:
    torch.manual_seed(0)
    obs = torch.randn(256, 9)
    batch = Batch(obs, torch.rand(256, 2) * 2 - 1, torch.zeros(256), obs, torch.zeros(256))
    target_mean, target_log_std = torch.full((256, 2), 1.5), torch.full((256, 2), -1.0)
    kls = {}
    for weight in (0.0, 5.0):
        torch.manual_seed(1)
        s = Specialist(9, 2)
        for _ in range(150):
            metrics = prior_update(s, batch, target_mean, target_log_std, weight)
        kls[weight] = metrics["kl_prior"]
    assert kls[5.0] < 0.1 * kls[0.0]


def test_predictor_finds_the_design_with_the_best_return(tmp_path) -> None:
    hc2 = get_morphology("halfcheetah", "hc2")
    designs = hc2.design_space.sample(24, seed=0)
    data = [(hc2, x, float(x[0] - x[1])) for x in designs]  # best: long back thigh, short front
    model, mean, std = fit_predictor(data, seed=0)
    assert std > 0 and model is not None

    ranked, selected = rank_by_predictor(data, [hc2], particles=16, pso_iters=15, seed=0)
    assert selected == 1 and ranked[0]["design"][0] > 0.5 and ranked[0]["design"][1] < 0.3


def test_the_predictors_dataset_is_each_stored_designs_performance(tmp_path) -> None:
    """best_returns reads a real store: one row per stored design, its best episodic return."""
    from sgmorph.collect import RandomPolicy, collect
    from sgmorph.store import Store

    store = Store(tmp_path / "store")
    hc2 = get_morphology("halfcheetah", "hc2")
    for k, design in enumerate(hc2.design_space.sample(2, seed=1)):
        collect(store, hc2, design, episodes=2, policy=RandomPolicy(2, seed=k), seed=k, max_steps=5)
    rows = best_returns(store, [hc2, get_morphology("halfcheetah", "hc4")])  # hc4: nothing stored
    stored = {r["design_id"]: r for r in store.designs("halfcheetah", "hc2")}
    assert len(rows) == 2 == len(stored) and all(m.id == "hc2" for m, _, _ in rows)
    best = sorted(r["best_return"] for r in stored.values())
    assert sorted(p for _, _, p in rows) == pytest.approx(best)


def test_committed_episodes_count_by_cycle(tmp_path) -> None:
    spec = micro("random")
    coadapt(tmp_path, spec, threads=1)
    counts = committed_episodes(open_run(tmp_path, spec))
    assert counts == {0: 1, 1: 1, 2: 1, 3: 1, 4: 2, 5: 2}


def test_a_damaged_run_file_or_a_file_as_runs_is_one_error(tmp_path) -> None:
    spec = micro("random")
    folder = tmp_path / "runs" / spec.run_id
    folder.mkdir(parents=True)
    for content, message in (("garbage{", "not a co-adaptation run"), ("[1, 2]", "holds list")):
        (folder / "coadapt.json").write_text(content)
        with pytest.raises(RunError, match=message):
            open_run(tmp_path / "runs", spec)
        with pytest.raises(RunError, match=message):
            load_spec(folder)
    settings = spec.to_dict()
    settings["scale"]["learning"]["sac.train_iters"] = 99
    (folder / "coadapt.json").write_text(json.dumps(settings))
    with pytest.raises(RunError, match=r"other settings \(scale.learning.sac.train_iters\)"):
        open_run(tmp_path / "runs", spec)
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(RunError, match="is a file, not a folder of runs"):
        open_run(afile, spec)
    assert afile.read_text() == ""
