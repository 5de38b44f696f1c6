"""Float32 layers through oneDNN (sgmorph.nn.onednn): the same values and gradients as torch's own
products to float32 rounding, for one layer and K stacked ones, separate and shared inputs and
whichever inputs need gradients; the CPUs that get it by default; the setting that overrides it;
and the networks' layers calling it where it is on."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.update_rates import OpRecorder
from sgmorph.errors import SgmorphError
from sgmorph.nn.gnn import GraphQ
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.nn.onednn import BACKEND_ENV, MIN_MULTIPLY_ADDS, OneDNNLinear, onednn_by_default, onednn_linear_enabled
from sgmorph.nn.stacked import Linear, StackedLinear
from sgmorph.morphology import load_family

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.usefixtures("one_torch_thread")
needs_onednn = pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")


@pytest.fixture
def backend(monkeypatch: pytest.MonkeyPatch):
    """Set SGMORPH_CPU_LINEAR for one test (the choice is read once per process, so it is read again)."""
    def choose(name: str) -> None:
        monkeypatch.setenv(BACKEND_ENV, name)
        onednn_linear_enabled.cache_clear()
    yield choose
    monkeypatch.delenv(BACKEND_ENV, raising=False)
    onednn_linear_enabled.cache_clear()


def oracle(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """torch's own products: nn.functional.linear for one layer, a batched product for K."""
    if weight.dim() == 2:
        return torch.nn.functional.linear(x, weight, bias)
    if x.dim() == 2:
        x = x.expand(weight.shape[0], *x.shape)
    out = torch.bmm(x, weight.transpose(1, 2))
    return out if bias is None else out + bias.unsqueeze(1)


@needs_onednn
@settings(max_examples=40, deadline=None)
@given(k=st.sampled_from([None, 1, 2, 3]), rows=st.integers(1, 50), features=st.integers(1, 70), out=st.integers(1, 70),
       shared=st.booleans(), input_grad=st.booleans(), weight_grad=st.booleans(), bias=st.booleans(),
       seed=st.integers(0, 2**31 - 1))
def test_onednn_layers_have_torchs_values_and_gradients(k: int | None, rows: int, features: int, out: int, shared: bool,
                                                        input_grad: bool, weight_grad: bool, bias: bool, seed: int) -> None:
    torch.manual_seed(seed)
    w_shape = (out, features) if k is None else (k, out, features)
    weight = torch.randn(*w_shape, requires_grad=weight_grad)
    b = torch.randn(*w_shape[:-1], requires_grad=weight_grad) if bias else None
    x_shape = (3, rows, features) if k is None else ((rows, features) if shared else (k, rows, features))
    x = torch.randn(*x_shape, requires_grad=input_grad)
    leaves = [t for t in (x, weight, b) if t is not None and t.requires_grad]
    ours, want = OneDNNLinear.apply(x, weight, b), oracle(x, weight, b)
    assert ours.shape == want.shape and torch.allclose(ours, want, rtol=1e-5, atol=1e-5)
    if leaves:
        g = torch.randn_like(want)
        for a, c in zip(torch.autograd.grad(ours, leaves, g), torch.autograd.grad(want, leaves, g)):
            assert a.shape == c.shape and torch.allclose(a, c, rtol=1e-5, atol=1e-4)  # sums in another order


def test_amd_processors_with_avx512_get_onednn_by_default() -> None:
    avx512 = frozenset({"avx2", "avx512f", "avx512bw"})
    assert onednn_by_default("AuthenticAMD", avx512)
    assert not onednn_by_default("AuthenticAMD", frozenset({"avx2", "fma"}))  # MKL's AVX2 kernels are the CPU's best
    assert not onednn_by_default("GenuineIntel", avx512)  # MKL runs AVX-512 on Intel
    assert not onednn_by_default(None, None)


@needs_onednn
def test_the_setting_overrides_the_cpu_and_a_wrong_value_is_named(backend) -> None:
    backend("onednn")
    assert onednn_linear_enabled()
    backend("mkl")
    assert not onednn_linear_enabled()
    backend("fast")
    with pytest.raises(SgmorphError, match="SGMORPH_CPU_LINEAR must be onednn or mkl .* not 'fast'"):
        onednn_linear_enabled()


def test_a_benchmark_names_a_wrong_setting_on_one_line() -> None:
    """A benchmark ends on a bad SGMORPH_CPU_LINEAR as a CLI command does: one line, exit 1."""
    env = {**os.environ, BACKEND_ENV: "fast"}
    done = subprocess.run([sys.executable, "-m", "bench.linear_backend", "--runs", "1", "--calls", "1"], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == ["error: SGMORPH_CPU_LINEAR must be onednn or mkl (or unset), not 'fast'"]
    assert done.stdout == ""


def _products(fn) -> list[str]:
    """The matrix products fn runs (the backend is chosen first: its check runs a product)."""
    onednn_linear_enabled()
    with OpRecorder() as recorder:
        fn()
    return [op.__name__ for op, *_ in recorder.calls]


@needs_onednn
def test_large_float32_products_call_onednn_where_it_is_on_and_torch_elsewhere(backend) -> None:
    torch.manual_seed(0)
    wide, narrow = Linear(64, 64), Linear(64, 2)
    stacked = StackedLinear(2, 64, 64)
    rows = MIN_MULTIPLY_ADDS // (64 * 64)
    x, few = torch.randn(rows, 64, requires_grad=True), torch.randn(rows - 1, 64)
    backend("onednn")
    assert _products(lambda: wide(x)) == ["_linear_pointwise"]
    assert _products(lambda: stacked(x).sum().backward()) == ["_linear_pointwise"] * 4 + ["bmm"]  # dW stays with MKL
    assert _products(lambda: narrow(x)) == ["addmm"]  # too little work to repay oneDNN's call
    assert _products(lambda: wide(few)) == ["addmm"]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert _products(lambda: wide(x)) == ["addmm"]  # autocast multiplies bfloat16 by itself
    backend("mkl")
    assert _products(lambda: wide(x)) == ["addmm"] and _products(lambda: stacked(x)) == ["baddbmm"]


@needs_onednn
def test_the_twin_critic_scores_alike_on_both_backends(backend) -> None:
    torch.manual_seed(0)
    m = load_family("halfcheetah").morphology("hc4")
    designs = torch.as_tensor(m.design_space.sample(3, seed=0))
    batch = GraphBatch.from_design_grid(m.graph, design_features(m.design_space, designs), torch.randn(4, 5), torch.randn(4, m.dof, 2))
    critic = GraphQ(batch.x.shape[-1])
    action = torch.rand(batch.x.shape[0]) * 2 - 1
    backend("mkl")
    want = critic(batch, action)
    backend("onednn")
    assert "_linear_pointwise" in _products(lambda: critic(batch, action))
    assert torch.allclose(critic(batch, action), want, rtol=1e-5, atol=1e-6)
