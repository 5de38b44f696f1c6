"""sgmorph's tanh (2 σ(2x) - 1) against its oracle, torch.tanh: values, gradients, dtypes."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sgmorph.nn.activations import tanh


def test_values_match_torch_tanh_over_the_whole_range() -> None:
    x = torch.linspace(-40.0, 40.0, 400_001)
    assert float((tanh(x) - torch.tanh(x)).abs().max()) < 2.5e-7
    special = torch.tensor([float("inf"), -float("inf"), 0.0, 1e-30, -1e-30])
    torch.testing.assert_close(tanh(special), torch.tensor([1.0, -1.0, 0.0, 0.0, 0.0]), atol=2e-7, rtol=0)
    assert torch.isnan(tanh(torch.tensor([float("nan")]))).all()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-30.0, 30.0, width=32), min_size=1, max_size=64))
def test_gradient_is_tanhs_own(values: list[float]) -> None:
    x = torch.tensor(values, requires_grad=True)
    grad = torch.linspace(-1.0, 1.0, len(values))
    (ours,) = torch.autograd.grad(tanh(x), x, grad)
    (oracle,) = torch.autograd.grad(torch.tanh(x), x, grad)
    torch.testing.assert_close(ours, oracle, atol=1e-6, rtol=0)


def test_gradient_is_the_derivative_of_the_forward_in_float64() -> None:
    x = torch.randn(40, dtype=torch.float64, generator=torch.Generator().manual_seed(0)).mul_(3).requires_grad_()
    assert torch.autograd.gradcheck(tanh, (x,))


def test_keeps_dtype_shape_and_works_without_autograd() -> None:
    x = torch.randn(2, 7, 5, generator=torch.Generator().manual_seed(1))
    y = tanh(x.bfloat16())
    assert y.dtype == torch.bfloat16 and y.shape == x.shape
    torch.testing.assert_close(y.float(), torch.tanh(x.bfloat16()).float(), atol=4e-3, rtol=0)
    with torch.inference_mode():
        torch.testing.assert_close(tanh(x), torch.tanh(x), atol=2.5e-7, rtol=0)
