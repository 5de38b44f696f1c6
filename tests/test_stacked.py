"""Stacked linear layers: a layer of one output (the critics' Q heads), whose backward is written
out, gives the values of the plain product and its input's gradient to the bit and its weight's
gradients to rounding, for separate and shared inputs and whichever of its inputs need gradients."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sgmorph.nn.stacked import StackedLinear

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def plain(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """The oracle: autograd through the plain batched product of the transposed weight."""
    if x.dim() == 2:
        x = x.expand(weight.shape[0], *x.shape)
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))


@settings(max_examples=30, deadline=None)
@given(k=st.integers(1, 3), rows=st.integers(1, 40), features=st.integers(1, 33), shared=st.booleans(),
       input_grad=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_a_one_output_layer_has_autograds_values_and_gradients(k: int, rows: int, features: int, shared: bool,
                                                               input_grad: bool, seed: int) -> None:
    torch.manual_seed(seed)
    layer = StackedLinear(k, features, 1)
    x = torch.randn(*((rows,) if shared else (k, rows)), features, requires_grad=input_grad)
    g = torch.randn(k, rows, 1)
    ours = layer(x)
    ours.backward(g)
    got = [layer.weight.grad, layer.bias.grad] + ([x.grad] if input_grad else [])
    weight, bias = layer.weight.detach().clone().requires_grad_(), layer.bias.detach().clone().requires_grad_()
    x_ref = x.detach().clone().requires_grad_(input_grad)
    ref = plain(x_ref, weight, bias)
    ref.backward(g)
    want = [weight.grad, bias.grad] + ([x_ref.grad] if input_grad else [])
    assert torch.equal(ours, ref)
    if input_grad:  # g W with one output is one product per element: the same to the bit
        assert torch.equal(x.grad, x_ref.grad)
    for a, b in zip(got, want):
        assert a.shape == b.shape and torch.allclose(a, b, rtol=1e-5, atol=1e-6)  # sums in another order


def test_a_frozen_one_output_layer_passes_gradients_to_its_input_only() -> None:
    torch.manual_seed(0)
    layer = StackedLinear(2, 8, 1).requires_grad_(False)
    x = torch.randn(2, 5, 8, requires_grad=True)
    layer(x).sum().backward()
    assert layer.weight.grad is None and layer.bias.grad is None
    assert torch.allclose(x.grad, layer.weight.expand(2, 5, 8))


def test_a_one_output_layer_under_bfloat16_autocast_keeps_the_plain_product() -> None:
    layer = StackedLinear(2, 8, 1)
    x = torch.randn(2, 5, 8, requires_grad=True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = layer(x)
    y.float().sum().backward()  # autograd's own product: no dtype mismatch in a written-out backward
    assert y.dtype == torch.bfloat16 and x.grad is not None and layer.weight.grad.dtype == torch.float32
