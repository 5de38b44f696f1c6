"""The MLP's hand-written pass (forward_saving_inputs, backward_by_hand) against autograd."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sgmorph.nn.mlp import MLP


@settings(max_examples=30, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 12), min_size=2, max_size=5),
    rows=st.integers(1, 9),
    extra_rows=st.integers(0, 5),
    weight_rows=st.integers(0, 9),
    seed=st.integers(0, 1000),
)
def test_backward_by_hand_matches_autograd(sizes: list[int], rows: int, extra_rows: int, weight_rows: int, seed: int) -> None:
    torch.manual_seed(seed)
    net = MLP(sizes[0], tuple(sizes[1:-1]), sizes[-1])
    weight_rows = min(weight_rows, rows)
    # the pass covers rows + extra_rows; the loss looks at the first `rows` of them only
    x = torch.randn(rows + extra_rows, sizes[0], requires_grad=True)
    grad_out = torch.randn(rows, sizes[-1])
    out, inputs = net.forward_saving_inputs(x.detach())
    torch.testing.assert_close(out, net(x).detach())

    # reference: weight gradients from the first weight_rows rows, input gradients from all `rows`
    y = net(x)[:rows]
    weights = list(net.parameters())
    (grad_x,) = torch.autograd.grad((y * grad_out).sum(), [x], retain_graph=True)
    expected = torch.autograd.grad((y[:weight_rows] * grad_out[:weight_rows]).sum(), weights, allow_unused=True)
    got_x = net.backward_by_hand(inputs, grad_out, weight_rows=weight_rows, input_grad=True)
    torch.testing.assert_close(got_x, grad_x[:rows])
    for p, g in zip(weights, expected):
        torch.testing.assert_close(p.grad, torch.zeros_like(p) if g is None else g)
