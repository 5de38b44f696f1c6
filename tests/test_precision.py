"""bfloat16 matrix products: float32 outputs, gradients close to float32, settings checked."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from sgmorph.config import ConfigError, load_config
from sgmorph.nn.mlp import MLP, TwinMLP
from sgmorph.nn.precision import cpu_flags, matmul_precision, native_bfloat16, resolve_precision


def test_hidden_products_run_in_bfloat16_and_outputs_stay_float32() -> None:
    torch.manual_seed(0)
    net = MLP(17, (200, 200), 3)
    x = torch.randn(256, 17)
    exact = net(x)
    with matmul_precision("bfloat16"):
        low = net(x)
    assert low.dtype == torch.float32
    error = (low - exact).abs().max() / exact.abs().max()
    assert 0 < error < 2e-2  # rounded (so bfloat16 really ran), but only at bfloat16's resolution


def test_critic_pass_in_bfloat16_gives_float32_gradients_along_the_exact_ones() -> None:
    torch.manual_seed(0)
    critic = TwinMLP(8, (64, 64), 1)
    rows = torch.randn(64, 8, requires_grad=True)
    target = torch.randn(2, 32)

    def grads(precision: str) -> list[torch.Tensor]:
        with matmul_precision(precision):
            q_data, q_other = critic(rows).squeeze(-1).chunk(2, dim=-1)
            loss = (q_data - target).square().mean() + q_other.mean()
        return list(torch.autograd.grad(loss, [rows, *critic.parameters()]))

    for low, exact in zip(grads("bfloat16"), grads("float32")):
        assert low.dtype == torch.float32
        # bfloat16 rounds the summands of each gradient entry: compare directions, not entries
        assert torch.cosine_similarity(low.flatten(), exact.flatten(), dim=0) > 0.99


def test_auto_means_bfloat16_only_where_the_cpu_has_it() -> None:
    assert resolve_precision("auto") == ("bfloat16" if native_bfloat16() else "float32")
    assert resolve_precision("float32") == "float32"
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision("float16")


def test_native_bfloat16_is_read_from_the_cpu_flags_not_from_onednn(tmp_path: Path) -> None:
    # oneDNN says "supported" on plain AVX-512 too, where bfloat16 is emulated and slower
    plain_avx512 = tmp_path / "intel"
    plain_avx512.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512bw avx512vl\n")
    epyc = tmp_path / "amd"
    epyc.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16 avx512_vnni\n")
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nFeatures\t: fp asimd sve bf16 i8mm\n")
    assert cpu_flags(str(plain_avx512)) == {"fpu", "sse2", "avx2", "avx512f", "avx512bw", "avx512vl"}
    assert not native_bfloat16(cpu_flags(str(plain_avx512)))
    assert native_bfloat16(cpu_flags(str(epyc)))
    assert native_bfloat16(cpu_flags(str(arm)))
    assert cpu_flags(str(tmp_path / "missing")) is None
    assert not native_bfloat16(frozenset())


def test_config_checks_precision_values() -> None:
    assert load_config(overrides=["graph_sac.precision=bfloat16"]).graph_sac.precision == "bfloat16"
    with pytest.raises(ConfigError, match="sac.precision: expected one of auto, float32, bfloat16"):
        load_config(overrides=["sac.precision=fp8"])
