"""build_policy and policy_design: the policies `collect` runs, built by name on a real store."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sgmorph.collect import RandomPolicy
from sgmorph.config import LearningConfig
from sgmorph.morphology import get_morphology
from sgmorph.policies import PolicyOptions, build_policy, policy_design
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.store import Store

CR3 = get_morphology("crawler", "cr3")


def test_random_runs_on_a_random_design_and_acts_in_bounds(tmp_path: Path) -> None:
    store = Store(tmp_path)
    assert policy_design("random", store, CR3, None, PolicyOptions()) == "random"  # collect samples it
    policy = build_policy("random", store, CR3, "random", PolicyOptions(), LearningConfig(), seed=3)
    action = policy.act(np.zeros(5 + 2 * CR3.dof))
    assert isinstance(policy, RandomPolicy) and action.shape == (CR3.dof,) and np.all(np.abs(action) <= 1)


def test_sac_trains_for_one_design_sampled_from_the_seed(tmp_path: Path) -> None:
    store = Store(tmp_path)
    first = policy_design("sac", store, CR3, "random", PolicyOptions(), seed=5)
    assert first == policy_design("sac", store, CR3, "random", PolicyOptions(), seed=5) != "random"
    assert np.allclose(CR3.validate_design(first), first)
    policy = build_policy("sac", store, CR3, first, PolicyOptions(train_iters=7), LearningConfig(), seed=5)
    assert isinstance(policy, SpecialistPolicy) and policy.train_iters == 7


def test_a_design_that_does_not_fit_and_an_unknown_kind_are_refused(tmp_path: Path) -> None:
    store = Store(tmp_path)
    with pytest.raises(Exception, match="design"):
        policy_design("random", store, CR3, [0.1], PolicyOptions())
    with pytest.raises(ValueError, match="unknown policy kind 'greedy'"):
        build_policy("greedy", store, CR3, "random", PolicyOptions(), LearningConfig())
