"""verify's training cache is keyed by everything that changes a training: the family, the body,
the design, the seed, the budget, the SAC settings and the training code's version. Real
store, simulation and trainings at a tiny budget."""

from __future__ import annotations

from pathlib import Path

import pytest

from sgmorph.collect import RandomPolicy, collect
from sgmorph.config import SACConfig
from sgmorph.design import training
from sgmorph.design.training import Budget
from sgmorph.design.verify import VerifyRequest, finished, prepare, run_verify, sac_settings
from sgmorph.morphology import load_family
from sgmorph.store import Store

FAMILIES = ("multiped", "multiped-stairs")
"""Same graph ids and design spaces, other terrain."""
TINY = Budget(episodes=2, updates=2, max_steps=8, eval_episodes=1)


def request(family: str, design: list[float], **changes) -> VerifyRequest:
    given = {"controls": 1, "seeds": [0], "budget": TINY, "controls_from": ("uniform",), **changes}
    return VerifyRequest(family=family, morphology="mp4b", designs=[design], **given)


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> tuple[Store, list[float]]:
    """One store with episodes of mp4b in both multiped families, and a design to check."""
    store = Store(tmp_path_factory.mktemp("cache") / "store")
    for name in FAMILIES:
        m = load_family(name).morphology("mp4b")
        collect(store, m, "random", episodes=1, policy=RandomPolicy(m.dof, seed=0), seed=0, max_steps=5)
    design = load_family("multiped").morphology("mp4b").design_space.sample(seed=3).tolist()
    return store, design


def test_the_two_multiped_families_share_no_training(both):
    store, design = both
    plans = [prepare(store, request(name, design)) for name in FAMILIES]
    flat, stairs = ([e.design for e in p.entries] for p in plans)
    assert flat == stairs  # the same designs and seed: only the family tells the trainings apart
    results = [run_verify(p, workers=1) for p in plans]
    paths = [{j.result_path for j in p.jobs()} for p in plans]
    assert len(paths[0]) == len(paths[1]) == 2 and not paths[0] & paths[1]
    for plan, name in zip(plans, FAMILIES):
        for job in plan.jobs():  # each family's trainings ran in its own body, in its own store
            assert job.result_path.exists()
            rows = Store(job.result_path.with_suffix("")).query("SELECT DISTINCT family FROM episodes")
            assert rows == [{"family": name}]
    assert all(r["pairs"] == 1 for r in results)


def test_a_sac_setting_or_the_code_version_retrains(both, monkeypatch):
    store, design = both
    plan = prepare(store, request("multiped", design))
    assert len(finished(plan)) == 2  # trained by the test above: a rerun would train nothing
    changed = prepare(store, request("multiped", design, sac=sac_settings(["sac.actor_lr=0.002"])))
    assert changed.sac == SACConfig(actor_lr=0.002) and finished(changed) == {}
    assert changed.jobs_folder != plan.jobs_folder and changed.verify_id != plan.verify_id
    assert finished(prepare(store, request("multiped", design, budget=Budget(2, 2, 8, 2)))) == {}
    monkeypatch.setattr(training, "TRAINING_CODE_VERSION", training.TRAINING_CODE_VERSION + 1)
    assert finished(prepare(store, request("multiped", design))) == {}


def test_the_job_folder_says_what_it_was_trained_with(both):
    store, design = both
    plan = prepare(store, request("multiped-stairs", design))
    job = plan.jobs()[0]
    assert job.key.startswith("multiped-stairs-mp4b-") and job.identity in job.key
    assert Path(job.folder).name == training.training_digest(TINY, SACConfig())
