"""Shared fixtures: a temporary store root and a CLI runner."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import pytest
from typer.testing import CliRunner

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as `sgmorph` sets it (cli/__init__.py), before a test imports torch


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture
def store_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "store"
    monkeypatch.setenv("SGMORPH_STORE", str(root))
    return root


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """Learning tests run on one torch thread: on a shared 2-core machine two threads wait on each other."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
