"""The objective of Eq. mopt, PSO and gradient ascent on a generalist whose Q is a known function of ξ."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sgmorph.design.gradient import gradient_ascent
from sgmorph.design.objective import Objective
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOSettings, optimise_design
from sgmorph.errors import AdvisorError
from sgmorph.morphology import load_family
from tests.test_design_support import KnownQ, start_states

OPT = np.array([0.3, -0.5, 0.7])


@pytest.fixture
def hc3():
    return load_family("halfcheetah").morphology("hc3b")


@pytest.fixture
def objective(hc3):
    s0_global, s0_nodes = start_states(hc3, 10)
    return Objective(KnownQ(OPT), hc3, s0_global, s0_nodes)


def test_objective_is_the_known_function(hc3, objective):
    s0_global, _ = start_states(hc3, 10)
    unit = np.array([OPT, [0.0, 0.0, 0.0], [-1.0, 1.0, -1.0]])
    designs = hc3.design_space.denormalise(unit)
    values = objective.evaluate(designs)
    expected = -((np.tanh(unit) - np.tanh(OPT)) ** 2).mean(axis=1) - s0_global[:, 0].mean().item()
    np.testing.assert_allclose(values.score, expected, atol=1e-5)
    np.testing.assert_allclose(values.uncertainty, 0.1 * s0_global[:, 0].abs().mean().item(), atol=1e-6)


def test_chunking_does_not_change_the_value(hc3):
    s0_global, s0_nodes = start_states(hc3, 37)
    designs = hc3.design_space.sample(23, seed=1)
    values = [
        Objective(KnownQ(OPT), hc3, s0_global, s0_nodes, chunk_transitions=c).evaluate(designs).score
        for c in (1, 10, 50, 10**6)
    ]
    for v in values[1:]:
        np.testing.assert_allclose(v, values[0], atol=1e-5)


def test_pso_finds_the_optimum(hc3, objective):
    result = optimise_design(objective, PinnedSpace(hc3.design_space, {}), PSOSettings(30, 40, seed=3))
    np.testing.assert_allclose(hc3.design_space.normalise(result.design), OPT, atol=0.05)
    assert result.evaluated.shape == (30 * 40, 3)
    assert result.score == pytest.approx(result.scores.max())
    assert np.all(result.evaluated >= hc3.design_space.low) and np.all(result.evaluated <= hc3.design_space.high)


def test_pso_is_seeded(hc3, objective):
    space = PinnedSpace(hc3.design_space, {})
    a = optimise_design(objective, space, PSOSettings(10, 5, seed=7))
    b = optimise_design(objective, space, PSOSettings(10, 5, seed=7))
    c = optimise_design(objective, space, PSOSettings(10, 5, seed=8))
    np.testing.assert_array_equal(a.evaluated, b.evaluated)
    assert not np.array_equal(a.evaluated, c.evaluated)


def test_pso_respects_pins(hc3, objective):
    name = hc3.design_space.names[1]
    result = optimise_design(objective, PinnedSpace(hc3.design_space, {name: 0.55}), PSOSettings(30, 40, seed=0))
    assert np.all(result.evaluated[:, 1] == 0.55)
    unit = hc3.design_space.normalise(result.design)
    np.testing.assert_allclose(unit[[0, 2]], OPT[[0, 2]], atol=0.05)


def test_pins_outside_the_bounds_or_unknown_are_errors(hc3):
    with pytest.raises(AdvisorError, match="outside"):
        PinnedSpace(hc3.design_space, {hc3.design_space.names[0]: 9.0})
    with pytest.raises(AdvisorError, match="no such parameter"):
        PinnedSpace(hc3.design_space, {"tail.length": 0.3})


def test_gradient_ascent_finds_the_optimum(hc3, objective):
    result = gradient_ascent(objective, PinnedSpace(hc3.design_space, {}), starts=4, steps=150, lr=0.05, seed=0)
    np.testing.assert_allclose(hc3.design_space.normalise(result.design), OPT, atol=0.03)
    assert result.score == pytest.approx(objective(result.design[None])[0])


def test_gradient_ascent_stays_in_bounds_and_keeps_pins(hc3, objective):
    space = hc3.design_space
    corner = KnownQ(np.array([3.0, 3.0, -3.0]))  # optimum outside [-1, 1]: ends on the bound
    s0_global, s0_nodes = start_states(hc3, 4)
    obj = Objective(corner, hc3, s0_global, s0_nodes)
    result = gradient_ascent(obj, PinnedSpace(space, {space.names[2]: 0.25}), starts=3, steps=80, lr=0.1)
    np.testing.assert_allclose(result.finals[:, :2], np.tile(space.high[:2], (3, 1)), atol=1e-9)
    np.testing.assert_array_equal(result.finals[:, 2], 0.25)


def test_objective_is_differentiable_in_the_design(hc3, objective):
    designs = torch.tensor(hc3.design_space.sample(5, seed=0), requires_grad=True)
    score = objective.differentiable(designs)
    (grad,) = torch.autograd.grad(score.sum(), designs)
    assert torch.all(torch.isfinite(grad)) and grad.abs().sum() > 0
    np.testing.assert_allclose(score.detach().numpy(), objective(designs.detach().numpy()), atol=1e-5)


def test_objective_without_start_states_is_an_error(hc3):
    with pytest.raises(AdvisorError, match="no start states"):
        Objective(KnownQ(OPT), hc3, torch.zeros(0, 5), torch.zeros(0, 3, 2))


def test_pso_leaves_logging_and_the_working_folder_alone(hc3, objective, tmp_path, monkeypatch):
    import logging

    monkeypatch.chdir(tmp_path)
    handlers = list(logging.getLogger().handlers)
    optimise_design(objective, PinnedSpace(hc3.design_space, {}), PSOSettings(4, 2))
    assert not (tmp_path / "report.log").exists()
    assert logging.getLogger().handlers == handlers
