"""The GNN: it sees the body layout, the numbering of the nodes does not matter, mixed-graph
batches, tanh-Gaussian maths."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import numpy as np

from bench.graph_sac_update import plain_copy
from sgmorph.config import GraphSACConfig
from sgmorph.design.objective import Objective
from sgmorph.morphology import TORSO, MorphGraph, load_family
from sgmorph.nn.gnn import GNNShape, GraphPolicy, GraphQ, aggregate, gather
from sgmorph.nn.graph_batch import GraphBatch, GraphGroup, design_features
from sgmorph.nn.heads import gaussian_kl, sample_tanh_gaussian
from sgmorph.rl.graph_sac import Generalist

SMALL = GNNShape(hidden_state=16, message_size=16, rounds=4, output_hidden=(32, 32))
D = 2  # design params per node
F_IN = 5 + 2 + D


def nets(seed: int = 0) -> tuple[GraphPolicy, GraphQ]:
    torch.manual_seed(seed)
    return GraphPolicy(F_IN, SMALL).double(), GraphQ(F_IN, SMALL).double()


def random_inputs(n: int, m: int, seed: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randn(m, 5, generator=g, dtype=torch.float64),
        torch.randn(m, n, 2, generator=g, dtype=torch.float64),
        torch.rand(n, D, generator=g, dtype=torch.float64) * 2 - 1,
        torch.rand(m, n, generator=g, dtype=torch.float64) * 2 - 1,
    )


@st.composite
def trees_and_orders(draw: st.DrawFn) -> tuple[MorphGraph, list[int]]:
    n = draw(st.integers(2, 7))
    parents = [TORSO] + [draw(st.integers(-1, i - 1)) for i in range(1, n)]
    order = draw(st.permutations(list(range(n))))
    layout = [tuple(draw(st.sampled_from([-1.0, -0.5, 0.0, 0.9, 1.0])) for _ in range(n)) for _ in range(3)]
    return MorphGraph(tuple(f"j{i}" for i in range(n)), tuple(parents), *layout), list(order)


@settings(max_examples=25, deadline=None)
@given(trees_and_orders(), st.integers(0, 10_000))
def test_gnn_is_invariant_to_relabelling_the_nodes(graph_order: tuple[MorphGraph, list[int]], seed: int) -> None:
    graph, order = graph_order
    policy, q = nets()
    g, nodes, feats, action = random_inputs(graph.num_nodes, 3, seed)
    batch = GraphBatch.from_groups([GraphGroup(graph, g, nodes, feats)])
    relabelled = GraphBatch.from_groups([GraphGroup(graph.permuted(order), g, nodes[:, order], feats[order])])
    with torch.no_grad():
        mean, log_std = policy(batch)
        mean_p, log_std_p = policy(relabelled)
        q_mean = batch.node_mean(q(batch, action.reshape(-1)))
        q_mean_p = relabelled.node_mean(q(relabelled, action[:, order].reshape(-1)))
    n = graph.num_nodes
    torch.testing.assert_close(mean_p.reshape(3, n), mean.reshape(3, n)[:, order])
    torch.testing.assert_close(log_std_p.reshape(3, n), log_std.reshape(3, n)[:, order])
    torch.testing.assert_close(q_mean_p, q_mean)


def test_batch_mixing_graphs_equals_each_graph_alone() -> None:
    family = load_family("crawler")
    policy, q = nets(1)
    groups, actions = [], []
    for k, morph in enumerate(family.morphologies):
        g, nodes, _, action = random_inputs(morph.dof, 4 + k, seed=k)
        feats = design_features(morph.design_space, morph.design_space.sample(seed=k)).double()
        groups.append(GraphGroup(morph.graph, g, nodes, feats))
        actions.append(action)
    mixed = GraphBatch.from_groups(groups)
    with torch.no_grad():
        mean, _ = policy(mixed)
        qm = mixed.node_mean(q(mixed, torch.cat([a.reshape(-1) for a in actions])))
        alone_mean = [policy(GraphBatch.from_groups([grp]))[0] for grp in groups]
        alone_q = [
            GraphBatch.from_groups([grp]).node_mean(q(GraphBatch.from_groups([grp]), a.reshape(-1)))
            for grp, a in zip(groups, actions)
        ]
    torch.testing.assert_close(mean, torch.cat(alone_mean))
    torch.testing.assert_close(qm, torch.cat(alone_q, dim=-1))
    assert [t.shape for t in mixed.split_nodes(mean)] == [(4 + k, m.dof) for k, m in enumerate(family.morphologies)]


def test_design_grid_orders_pairs_design_major() -> None:
    morph = load_family("halfcheetah").morphology("hc3b")
    torch.manual_seed(0)
    policy = GraphPolicy(5 + 2 + 1, SMALL).double()
    g, nodes, _, _ = random_inputs(3, 4, seed=3)
    designs = morph.design_space.sample(2, seed=0)
    feats = design_features(morph.design_space, designs).double()
    grid = GraphBatch.from_design_grid(morph.graph, feats, g, nodes)
    with torch.no_grad():
        mean = policy(grid)[0].reshape(2, 4, 3)
        second = policy(GraphBatch.from_morphology(morph, g, nodes, feats[1]))[0].reshape(4, 3)
    torch.testing.assert_close(mean[1], second)


def test_tanh_gaussian_log_prob_matches_torch_distributions() -> None:
    torch.manual_seed(0)
    mean, log_std = torch.randn(1000, dtype=torch.float64), torch.randn(1000, dtype=torch.float64) * 0.5
    action, log_prob = sample_tanh_gaussian(mean, log_std)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()), [torch.distributions.TanhTransform()]
    )
    torch.testing.assert_close(log_prob, dist.log_prob(action.clamp(-1 + 1e-12, 1 - 1e-12)), rtol=1e-6, atol=1e-4)
    det, _ = sample_tanh_gaussian(mean, log_std, deterministic=True)
    torch.testing.assert_close(det, torch.tanh(mean))


def test_gaussian_kl_matches_torch_distributions() -> None:
    torch.manual_seed(0)
    mp, lp, mq, lq = (torch.randn(50, dtype=torch.float64) for _ in range(4))
    normal = torch.distributions.Normal
    expected = torch.distributions.kl_divergence(normal(mp, lp.exp()), normal(mq, lq.exp()))
    torch.testing.assert_close(gaussian_kl(mp, lp, mq, lq), expected)
    assert math.isclose(float(gaussian_kl(mp, lp, mp, lp).abs().max()), 0.0, abs_tol=1e-12)


def _objective_values(morphology_id: str, designs: list[list[float]]) -> torch.Tensor:
    """o(ξ, G) of an untrained generalist (fixed seed) at fixed start states, one value per design."""
    morph = load_family("halfcheetah").morphology(morphology_id)
    torch.manual_seed(0)
    gen = Generalist(1, GraphSACConfig(precision="float32"))
    g = torch.Generator().manual_seed(1)
    s0_global, s0_nodes = torch.randn(8, 5, generator=g), torch.randn(8, morph.dof, 2, generator=g)
    return torch.as_tensor(Objective(gen, morph, s0_global, s0_nodes)(np.array(designs)))


def test_mirrored_graphs_hc3b_and_hc3f_are_told_apart() -> None:
    """hc3b and hc3f are one tree up to relabelling (a shin behind or in front); the body layout
    must make their Q values and objective differ for the same design values and start states."""
    family = load_family("halfcheetah")
    torch.manual_seed(0)
    gen = Generalist(1, GraphSACConfig(precision="float32"))
    g = torch.Generator().manual_seed(2)
    s0_global, s0_nodes, action = torch.randn(6, 5, generator=g), torch.randn(6, 3, 2, generator=g), torch.zeros(18)
    q = {}
    for mid in ("hc3b", "hc3f"):
        morph = family.morphology(mid)
        batch = GraphBatch.from_morphology(morph, s0_global, s0_nodes, design_features(morph.design_space, [0.3, 0.45, 0.55]))
        with torch.no_grad():
            q[mid] = gen.q(batch, action)
    assert (q["hc3b"] - q["hc3f"]).abs().min() > 1e-4
    o_back, o_front = _objective_values("hc3b", [[0.3, 0.45, 0.55]]), _objective_values("hc3f", [[0.3, 0.45, 0.55]])
    assert abs(float(o_back - o_front)) > 1e-4


def test_hc2_back_and_front_thigh_are_not_interchangeable() -> None:
    o = _objective_values("hc2", [[0.25, 0.55], [0.55, 0.25]])
    assert abs(float(o[0] - o[1])) > 1e-4


def test_torso_sibling_edges_say_which_way_they_point() -> None:
    graph = load_family("halfcheetah").morphology("hc2").graph
    edge_index, features = graph.edges()
    by_edge = {(int(s), int(d)): tuple(float(v) for v in f) for s, d, f in zip(edge_index[0], edge_index[1], features)}
    # bthigh (back, mount -1) -> fthigh (front, mount 1) points forwards; the reverse edge backwards
    assert by_edge == {(0, 1): (0.0, 1.0), (1, 0): (0.0, -1.0)}
    assert graph.body_features()[:, 0].tolist() == [-1.0, 1.0]


def test_message_passing_computes_the_plain_rounds_of_the_paper() -> None:
    """Oracle: the plain form (nn.Linear on [h_src, e] and on [x, f, m̂, h], torch.tanh, every
    round's products from h_0 = 0, the whole batch) with the same weights, on a batch of two
    graphs; for the stacked twin critic and for the policy's single network."""
    family = load_family("halfcheetah")
    groups = []
    for k, mid in enumerate(("hc3b", "hc6")):
        m = family.morphology(mid)
        g = torch.Generator().manual_seed(k)
        feats = design_features(m.design_space, m.design_space.sample(4, seed=k))
        groups.append(GraphGroup(m.graph, torch.randn(4, 5, generator=g), torch.randn(4, m.dof, 2, generator=g), feats))
    batch = GraphBatch.from_groups(groups)
    torch.manual_seed(0)
    gen = Generalist(family.morphologies[0].design_space.params_per_node, GraphSACConfig(precision="float32"))
    s = batch.structure
    graph = (s.src, s.dst, s.edge_attr)
    action = torch.rand(s.num_nodes) * 2 - 1
    with torch.no_grad():
        x = torch.cat([batch.x, action.unsqueeze(-1), s.node_attr], -1)
        oracle = torch.stack([plain_copy(gen.critic.gnn, gen.critic.output, k)(x, *graph).squeeze(-1) for k in range(2)])
        torch.testing.assert_close(gen.critic(batch, action), oracle, atol=2e-5, rtol=1e-5)
        mean, _ = gen.policy(batch)
        plain_mean = plain_copy(gen.actor.gnn, gen.actor.output)(torch.cat([batch.x, s.node_attr], -1), *graph)[:, 0]
        torch.testing.assert_close(mean, plain_mean, atol=2e-5, rtol=1e-5)


@settings(max_examples=40, deadline=None)
@given(k=st.integers(1, 3), nodes=st.integers(1, 9), edges=st.integers(0, 20), seed=st.integers(0, 2**31 - 1))
def test_stacked_gather_and_aggregate_are_each_twins_own(k: int, nodes: int, edges: int, seed: int) -> None:
    """The K twins' gather and sum aggregation (one node axis of K copies) give, for every twin,
    its own rows and its own sums: values[k][index] and Σ over the edges into each node."""
    g = torch.Generator().manual_seed(seed)
    index = torch.randint(0, nodes, (edges,), generator=g)
    values = torch.randn(k, nodes, 3, generator=g, dtype=torch.float64)
    messages = torch.randn(k, edges, 3, generator=g, dtype=torch.float64)
    gathered, summed = gather(values, index), aggregate(messages, index, nodes)
    for twin in range(k):
        assert torch.equal(gathered[twin], values[twin][index])
        expected = torch.stack([messages[twin][index == i].sum(0) for i in range(nodes)])
        torch.testing.assert_close(summed[twin], expected)
        torch.testing.assert_close(aggregate(messages[twin], index, nodes), expected)


@settings(max_examples=30, deadline=None)
@given(sizes=st.lists(st.tuples(st.integers(1, 4), st.integers(2, 7)), min_size=1, max_size=4),
       lead=st.sampled_from([(), (1,), (2,)]), seed=st.integers(0, 2**31 - 1))
def test_node_mean_is_each_transitions_own_mean_with_its_gradient(sizes: list[tuple[int, int]], lead: tuple[int, ...],
                                                                  seed: int) -> None:
    """node_mean of a batch of one or several graphs averages exactly each transition's own
    nodes (any leading dimensions, e.g. the twins), and its gradient is 1/N on each node."""
    g = torch.Generator().manual_seed(seed)
    groups = []
    for m, n in sizes:
        graph = MorphGraph(tuple(f"j{i}" for i in range(n)), (TORSO, *range(n - 1)))
        groups.append(GraphGroup(graph, torch.randn(m, 5, generator=g), torch.randn(m, n, 2, generator=g),
                                 torch.zeros(n, D)))
    batch = GraphBatch.from_groups(groups)
    values = torch.randn(*lead, batch.x.shape[0], generator=g, dtype=torch.float64, requires_grad=True)
    mean = batch.node_mean(values)
    owner = batch.structure.graph_of_node
    expected = torch.stack([values[..., owner == t].mean(-1) for t in range(batch.num_graphs)], dim=-1)
    torch.testing.assert_close(mean, expected)
    mean.sum().backward()
    sizes_of_nodes = torch.cat([torch.full((m * n,), 1.0 / n, dtype=torch.float64) for m, n in sizes])
    torch.testing.assert_close(values.grad, sizes_of_nodes.expand_as(values))
