"""The small things of the command line a user meets: --version, help that shows
flags as flags and --debug everywhere, --threads on every learning command reaching torch,
the README's import from any directory, and gymnasium.make of every shipped family."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Iterator

import gymnasium
import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

import sgmorph
from sgmorph.morphology import load_family
from sgmorph.morphology.spec import BUILTIN_FAMILIES
from sgmorph.sim import MorphEnv
from sgmorph_cli.app import app

LEARNING = ("train-generalist", "distill", "collect", "coadapt", "propose", "score", "landscape", "quickstart")
"""The commands that run torch."""


def commands(group: typer.core.TyperGroup, path: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    """The path of every command of the CLI, groups included (e.g. ('store', 'info'))."""
    for name, command in group.commands.items():
        yield (*path, name)
        if hasattr(command, "commands"):
            yield from commands(command, (*path, name))


ALL = tuple(commands(typer.main.get_command(app)))  # type: ignore[arg-type]


def test_version(runner: CliRunner) -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"sgmorph {sgmorph.__version__}"


@pytest.mark.parametrize("path", [(), *ALL], ids=lambda p: " ".join(p) or "sgmorph")
def test_help_shows_flags_as_flags_and_debug(runner: CliRunner, path: tuple[str, ...]) -> None:
    result = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "<bool>" not in result.stdout
    lines = {line.split()[1]: line for line in result.stdout.splitlines() if line.startswith("│ ") and "--" in line}
    assert "--debug" in lines and "Show tracebacks on errors." in lines["--debug"]
    assert "Show this message and exit." in lines["--help"]


def test_debug_after_a_subcommand_still_shows_the_traceback(runner: CliRunner, tmp_path: Path) -> None:
    result = runner.invoke(app, ["store", "info", "--store", str(tmp_path / "none"), "--debug"])
    assert result.exit_code != 0 and result.exception is not None and not isinstance(result.exception, SystemExit)


@pytest.mark.parametrize("command", LEARNING)
def test_every_learning_command_takes_threads(runner: CliRunner, command: str) -> None:
    result = runner.invoke(app, [command, "--help"], env={"COLUMNS": "200"})
    assert "--threads" in result.stdout


@pytest.fixture
def torch_threads() -> Iterator[None]:
    """Restore torch's threads after a test that lets a command set them."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def failing_args(command: str, tmp_path: Path) -> list[str]:
    """Arguments that make `command` fail on a store or family that does not exist, after it set
    its threads (they are set before any work)."""
    store = ["--store", str(tmp_path / "no-store")]
    return {
        "train-generalist": ["train-generalist", *store],
        "distill": ["distill", "--env", "halfcheetah", "--morphology", "hc2", "--design", "random", *store],
        "collect": ["collect", "--env", "no-such-family", "--morphology", "x", "--policy", "sac", *store],
        "coadapt": ["coadapt", "--env", "no-such-family", "--runs", str(tmp_path / "runs")],
        "propose": ["propose", "--env", "halfcheetah", *store],
        "score": ["score", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.4,0.4", *store],
        "landscape": ["landscape", "--env", "halfcheetah", "--morphology", "hc2", "-o", str(tmp_path / "m.png"), *store],
        "quickstart": ["quickstart", "--env", "no-such-family", *store],
    }[command]


@pytest.mark.parametrize("command", LEARNING)
def test_threads_reach_torch(runner: CliRunner, tmp_path: Path, torch_threads: None, command: str) -> None:
    torch.set_num_threads(1)
    assert runner.invoke(app, failing_args(command, tmp_path)).exit_code == 1
    assert torch.get_num_threads() == 1, "the default is one thread"
    assert runner.invoke(app, [*failing_args(command, tmp_path), "--threads", "3"]).exit_code == 1
    assert torch.get_num_threads() == 3


def test_threads_beat_the_configs_num_threads(runner: CliRunner, tmp_path: Path, torch_threads: None) -> None:
    args = failing_args("train-generalist", tmp_path)
    runner.invoke(app, [*args, "--set", "num_threads=3"])
    assert torch.get_num_threads() == 3
    runner.invoke(app, [*args, "--set", "num_threads=3", "--threads", "2"])
    assert torch.get_num_threads() == 2


def test_commands_set_a_passive_openmp_wait_policy_before_torch_loads() -> None:
    code = ("import sys, sgmorph_cli.app, os; "
            "print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["PASSIVE", "False"]


def test_readme_import_works_from_any_directory(tmp_path: Path) -> None:
    args = ["import", "datasets/hc3b-run.mcap-bag", "--mapping", "datasets/rosbag.mapping.yaml", "--json",
            "--store", str(tmp_path / "store")]
    done = subprocess.run([str(Path(sys.executable).parent / "sgmorph"), *args], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert (report["family"], report["morphology"], report["episodes"], report["steps"]) == ("halfcheetah", "hc3b", 2, 160)


def test_a_missing_file_under_datasets_is_still_an_error(runner: CliRunner, tmp_path: Path) -> None:
    result = runner.invoke(app, ["import", "datasets/no-such-run.csv", "--mapping", "datasets/csv.mapping.yaml",
                                 "--store", str(tmp_path / "store")])
    assert result.exit_code == 1 and "no-such-run.csv" in result.stderr


@pytest.mark.parametrize("family", BUILTIN_FAMILIES)
def test_gymnasium_make_runs_every_shipped_family(family: str) -> None:
    morphology = load_family(family).morphologies[-1]
    design = morphology.design_space.sample(seed=3)
    env = gymnasium.make(f"sgmorph/{family}-v0", morphology=morphology.id, design=design.tolist())
    direct = MorphEnv(morphology, design)
    try:
        assert env.spec is not None and env.spec.id == f"sgmorph/{family}-v0"
        obs, _ = env.reset(seed=5)
        same, _ = direct.reset(seed=5)
        actions = np.random.default_rng(0).uniform(-1, 1, (20, morphology.dof)).astype(np.float32)
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            same, same_reward, *_ = direct.step(action)
            assert env.observation_space.contains(obs)
            np.testing.assert_array_equal(obs, same)  # the very simulation sgmorph runs
            assert reward == same_reward
            if terminated or truncated:
                break
        assert info["x"] != 0.0  # the robot moved
    finally:
        env.close()
        direct.close()


def test_gymnasium_make_without_importing_sgmorph_first() -> None:
    code = ("import gymnasium; env = gymnasium.make('sgmorph:sgmorph/halfcheetah-v0', morphology='hc2', "
            "design='random', seed=0); env.reset(seed=0); print(env.step(env.action_space.sample())[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "(9,)"
