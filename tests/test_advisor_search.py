"""The advisor's search levers on a generalist whose Q is a known function of ξ, over a real
store: the trust region around stored designs, PSO boundaries, the twin-gap penalty, the
twin mean, twin-gap ties, and the critic convergence estimate."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sgmorph.collect import RandomPolicy, collect
from sgmorph.design.advisor import SearchSettings, optimise_pool
from sgmorph.design.records import score_ties
from sgmorph.design.region import nearest_distance, swarm_start, trust_penalty
from sgmorph.design.objective import Objective
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOSettings, pso_maximise
from sgmorph.design.trust import CONVERGED, critic_convergence, updates_to_converge
from sgmorph.errors import AdvisorError
from sgmorph.morphology import load_family
from sgmorph.store import Store
from tests.test_design_support import KnownQ

OPT = np.array([0.9, 0.9, 0.9])
"""The known Q's best design: a corner far from the stored designs below."""
STORED = np.array([[-0.6, -0.5, -0.6], [-0.2, -0.7, 0.0]])


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory):
    """A real store with two stored designs of hc3b, and the known-Q objective over its start states."""
    m = load_family("halfcheetah").morphology("hc3b")
    store = Store(tmp_path_factory.mktemp("search") / "store")
    for k, unit in enumerate(STORED):
        collect(store, m, m.design_space.denormalise(unit[None])[0], episodes=2, policy=RandomPolicy(m.dof, seed=k),
                seed=k, max_steps=5)
    s0_global, s0_nodes = store.start_states("halfcheetah", "hc3b")
    return m, store, s0_global, s0_nodes


def search(scene, **changes):
    m, store, s0_global, s0_nodes = scene
    s = SearchSettings(particles=24, pso_iters=30, **changes)
    objective = Objective(KnownQ(OPT), m, s0_global, s0_nodes, twin=s.twin, gap_penalty=s.gap_penalty)
    (best,) = optimise_pool([objective], store, None, s)
    return m, best


def test_without_a_trust_region_the_search_goes_to_the_corner(scene):
    m, best = search(scene, trust_radius=0.0)
    np.testing.assert_allclose(m.design_space.normalise(best.design), OPT, atol=0.08)
    assert best.support["nearest"]["distance"] > 1.0


@pytest.mark.parametrize("radius", [0.1, 0.3])
def test_the_trust_region_keeps_the_design_near_the_data_and_moves_towards_the_optimum(scene, radius):
    m, best = search(scene, trust_radius=radius)
    distance = best.support["nearest"]["distance"]
    assert distance <= radius + 0.01
    stored_values = Objective(KnownQ(OPT), m, scene[2], scene[3]).evaluate(m.design_space.denormalise(STORED)).score
    assert best.score > stored_values.max()  # it improves on the best stored design, within the region


def test_swarm_starts_inside_the_region(scene):
    m = scene[0]
    start = swarm_start(PinnedSpace(m.design_space, {}), m.design_space.denormalise(STORED), 20, 0.2, seed=0)
    d, _ = nearest_distance(m.design_space, m.design_space.denormalise(start), m.design_space.denormalise(STORED))
    assert start.shape == (20, 3) and np.all(d <= 0.2 + 1e-9)
    np.testing.assert_allclose(start[:2], STORED, atol=1e-12)  # the stored designs themselves start the search
    assert trust_penalty(np.array([0.1, 0.3]), 0.2).tolist() == pytest.approx([0.0, 10.0])
    assert trust_penalty(np.array([0.1, 0.3]), 0.2, scale=0.5).tolist() == pytest.approx([0.0, 5.0])


class ScaledQ(KnownQ):
    """KnownQ in other units: every Q value times 1,000."""

    def critic(self, batch, action):
        return 1000.0 * super().critic(batch, action)


def test_the_trust_penalty_is_in_units_of_the_scores(scene):
    """Scores in other units search alike: the penalty counts standard deviations of the scores."""
    m, store, s0_global, s0_nodes = scene
    s = SearchSettings(particles=24, pso_iters=30, trust_radius=0.1, precision="float32")
    found = []
    for q in (KnownQ(OPT), ScaledQ(OPT)):
        (best,) = optimise_pool([Objective(q, m, s0_global, s0_nodes)], store, None, s)
        found.append(m.design_space.normalise(best.design))
    np.testing.assert_allclose(found[0], found[1], atol=1e-3)


def test_reflective_boundaries_do_not_wrap_to_the_other_bound():
    """f rises towards the +1 corner: periodic handling puts overshooting particles near -1,
    reflective keeps them near the bound they crossed."""
    def f(x: np.ndarray) -> np.ndarray:
        return x.sum(axis=1)

    wrapped = {}
    for boundary in ("periodic", "reflective", "nearest"):
        best, value, positions, _ = pso_maximise(f, 3, PSOSettings(30, 25, seed=1, boundary=boundary))
        wrapped[boundary] = float(np.mean(positions[5:] < -0.8))
        assert np.all(np.abs(positions) <= 1.0 + 1e-12)
        if boundary != "periodic":
            assert value > 2.85
    assert wrapped["periodic"] > 2 * max(wrapped["reflective"], 0.01)
    with pytest.raises(ValueError, match="boundary"):
        PSOSettings(boundary="sticky")


def test_gap_penalty_and_twin_mean_change_the_score_as_defined(scene):
    m, _, s0_global, s0_nodes = scene
    designs = m.design_space.sample(6, seed=2)
    plain = Objective(KnownQ(OPT), m, s0_global, s0_nodes).evaluate(designs)
    penalised = Objective(KnownQ(OPT), m, s0_global, s0_nodes, gap_penalty=2.0).evaluate(designs)
    mean = Objective(KnownQ(OPT), m, s0_global, s0_nodes, twin="mean").evaluate(designs)
    np.testing.assert_allclose(penalised.score, plain.score - 2.0 * plain.uncertainty, atol=1e-6)
    np.testing.assert_allclose(mean.score, plain.score + plain.uncertainty / 2, atol=1e-6)  # two heads
    x = torch.as_tensor(designs)
    diff = Objective(KnownQ(OPT), m, s0_global, s0_nodes, gap_penalty=2.0).differentiable(x)
    np.testing.assert_allclose(diff.detach().numpy(), penalised.score, atol=1e-5)
    with pytest.raises(AdvisorError, match="twin"):
        Objective(KnownQ(OPT), m, s0_global, s0_nodes, twin="max")
    with pytest.raises(AdvisorError, match="--gap-penalty"):
        SearchSettings(gap_penalty=-1.0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(0, 1)), min_size=1, max_size=8))
def test_twin_gap_ties_are_symmetric_and_need_a_gap(rows):
    scores, gaps = [s for s, _ in rows], [g for _, g in rows]
    ties = score_ties(scores, gaps)
    for i in range(len(rows)):
        partners = [j for j in range(len(rows)) if j != i and abs(scores[i] - scores[j]) < max(gaps[i], gaps[j])]
        assert ties[i] == bool(partners)
    assert not any(score_ties(scores, [0.0] * len(rows)))


@settings(max_examples=50, deadline=None)
@given(st.floats(0.001, 0.5), st.floats(0.8, 0.999))
def test_convergence_estimate_reaches_its_threshold_where_it_says(tau, gamma):
    n = updates_to_converge(tau, gamma)
    assert critic_convergence(n, tau, gamma) >= CONVERGED > critic_convergence(n - 1, tau, gamma)
    assert critic_convergence(0, tau, gamma) == 0.0


def test_convergence_of_the_paper_settings():
    """τ 0.01 and γ 0.975: ~12 % after 500 updates, 95 % after about 11,800."""
    assert critic_convergence(500, 0.01, 0.975) == pytest.approx(0.119, abs=0.001)
    assert 11_000 < updates_to_converge(0.01, 0.975) < 12_500


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.floats(0.01, 0.5))
def test_near_data_designs_lie_within_the_radius_of_a_stored_design(seed, stored_count, radius):
    """The near-data controls' draw: inside the bounds, each within `radius` of a stored design."""
    from sgmorph.design.region import near_data_designs

    space = load_family("halfcheetah").morphology("hc3b").design_space
    rng = np.random.default_rng(seed)
    stored = space.sample(stored_count, seed=rng)
    designs = np.array(near_data_designs(space, stored, 6, radius, rng))
    assert np.all(designs >= space.low - 1e-12) and np.all(designs <= space.high + 1e-12)
    distance, _ = nearest_distance(space, designs, stored)
    assert np.all(distance <= radius + 1e-9)
