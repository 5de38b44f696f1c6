"""The benchmarks' own pieces: the products-only replay runs exactly the matrix products of the
call it recorded; the products' table groups them by kind with their counts and rates; the FLOP
count matches the products' sizes; the plain references' policy sample and target update compute
what their docstrings say; a benchmark's counts refuse what is not a whole number of at least 1;
interleaved timing alternates the variants; and the fused objective scores what the reference
scores."""

from __future__ import annotations

import argparse

import pytest
import torch

from bench import update_rates
from bench.args import count, counts
from bench.objective import plain_networks, reference
from bench.objective_fused import FusedGNN, fused_scores
from bench.update_rates import OpRecorder, gflop_per_call, plain_polyak, plain_tanh_gaussian, product_replay, product_times
from sgmorph.morphology import load_family
from sgmorph.rl.graph_sac import Generalist


def _layers() -> None:
    """A forward and backward pass of two linear layers: products, a ReLU, sums, copies."""
    x = torch.randn(32, 8)
    w1, w2 = torch.randn(16, 8, requires_grad=True), torch.randn(4, 16, requires_grad=True)
    b = torch.zeros(16, requires_grad=True)
    (torch.relu(torch.addmm(b, x, w1.t())) @ w2.t()).square().sum().backward()


def _layout(calls: list[tuple]) -> list[tuple]:
    return [(op.__name__, [(tuple(a.shape), a.stride()) for a in args if isinstance(a, torch.Tensor)])
            for op, args, _, _ in calls]


def test_replay_runs_the_same_products_and_nothing_else() -> None:
    with OpRecorder() as original:
        _layers()
    replay = product_replay(_layers)
    with OpRecorder() as replayed:
        replay()
    assert len(original.calls) >= 4  # forward and backward products
    assert _layout(replayed.calls) == _layout(original.calls)  # same shapes, same (transposed) layouts, same order
    with OpRecorder(ops=None) as everything:
        replay()
    assert {op.__name__ for op, *_ in everything.calls} <= {"mm", "addmm"}  # no ReLU, sum or copy in the replay


_real_recorded = update_rates._recorded_products  # before a test replaces it


def test_product_times_groups_products_by_kind_and_rates_them_by_their_flop(monkeypatch: pytest.MonkeyPatch) -> None:
    """Three products of one kind and one of another make two rows, with their counts, the
    milliseconds of all calls of a kind and its GFLOP/s (a clock each product advances by 1 µs)."""
    a, b, c = torch.randn(64, 32), torch.randn(32, 16), torch.randn(16, 8)

    def products() -> None:
        for _ in range(3):
            a @ b
        (a @ b) @ c  # one more of the first kind, one of another

    clock = [0.0]
    monkeypatch.setattr(update_rates.time, "perf_counter", lambda: clock[0])

    def ticking(out_op):
        def call(*args, **kwargs):
            clock[0] += 1e-6
            return out_op(*args, **kwargs)
        return call

    monkeypatch.setattr(update_rates, "_recorded_products", lambda fn: [
        (op, ticking(out_op), args, kwargs) for op, out_op, args, kwargs in _real_recorded(fn)])
    rows = product_times(products)
    assert [(row["operands"], row["calls"]) for row in rows] == [([[64, 32], [32, 16]], 4), ([[64, 16], [16, 8]], 1)]
    assert [row["ms"] for row in rows] == pytest.approx([0.004, 0.001])
    assert [row["gflops"] for row in rows] == [66, 16]  # 2 * 64 * 32 * 16 and 2 * 64 * 16 * 8 FLOP in 1 µs


def test_flop_count_is_that_of_the_products() -> None:
    a, b = torch.randn(64, 32), torch.randn(32, 16)
    assert gflop_per_call(lambda: a @ b) * 1e9 == 2 * 64 * 32 * 16


def test_plain_tanh_gaussian_log_prob_is_that_of_the_squashed_normal() -> None:
    torch.manual_seed(0)
    mean, log_std = torch.randn(64), torch.randn(64).clamp(-2, 1)
    torch.manual_seed(1)
    a, log_prob = plain_tanh_gaussian(mean, log_std)
    torch.manual_seed(1)
    u = mean + log_std.exp() * torch.randn(64)
    expected = torch.distributions.Normal(mean, log_std.exp()).log_prob(u) - torch.log(1 - torch.tanh(u) ** 2 + 1e-6)
    torch.testing.assert_close(a, torch.tanh(u))
    torch.testing.assert_close(log_prob, expected)


def test_plain_polyak_moves_targets_tau_of_the_way() -> None:
    sources, targets = [torch.ones(3), torch.full((2, 2), 3.0)], [torch.zeros(3), torch.ones(2, 2)]
    plain_polyak(targets, sources, 0.25)
    torch.testing.assert_close(targets, [torch.full((3,), 0.25), torch.full((2, 2), 1.5)])


def test_a_benchmark_count_is_a_whole_number_of_at_least_one() -> None:
    assert count("3") == 3 and counts("1024,2048") == [1024, 2048]
    for bad in ("0", "-1", "x", "2.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            count(bad)
    with pytest.raises(argparse.ArgumentTypeError):
        counts("1024,0")


def test_interleaved_rates_alternate_the_order_and_time_each_variant_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every variant makes `updates` updates, one per round, the order reversed every other round,
    and its rate counts only the time of its own updates (a clock that each update advances)."""
    clock = [0.0]
    monkeypatch.setattr(update_rates.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(update_rates.time, "process_time", lambda: clock[0] / 2)
    calls: list[str] = []

    def variant(name: str, seconds: float):
        def update() -> None:
            calls.append(name)
            clock[0] += seconds
        return update

    rates = update_rates.interleaved_rates({"plain": variant("plain", 0.1), "fast": variant("fast", 0.025)}, 4)
    assert calls == ["plain", "fast", "fast", "plain"] * 2
    assert rates["plain"] == pytest.approx((10.0, 20.0))
    assert rates["fast"] == pytest.approx((40.0, 80.0))


@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")
def test_the_fused_objective_scores_what_the_reference_scores() -> None:
    """bench.objective_fused's fused oneDNN layers (activations as post-ops, concatenated inputs,
    round 0 without its zero products, one pass per twin) score designs as bench.objective's
    reference does, pass by pass (3 designs, 2 a pass); in bfloat16 close to it."""
    torch.manual_seed(0)
    m = load_family("halfcheetah").morphology("hc6")
    gen = Generalist(m.design_space.params_per_node)
    policy, twins = plain_networks(gen)
    designs = torch.as_tensor(m.design_space.sample(3, seed=1))
    s0_global, s0_nodes = torch.randn(5, 5), torch.randn(5, m.dof, 2)
    expected = reference(policy, twins, m, designs, s0_global, s0_nodes)
    assert float(expected.max() - expected.min()) > 1e-4  # the designs score apart
    for dtype, tolerance in ((torch.float32, 1e-6), (torch.bfloat16, 2e-3)):
        nets = FusedGNN(policy, dtype), [FusedGNN(t, dtype) for t in twins]
        scores = fused_scores(*nets, m, designs, s0_global, s0_nodes, per_pass=2)
        assert torch.allclose(scores, expected, rtol=0, atol=tolerance), (dtype, scores - expected)
