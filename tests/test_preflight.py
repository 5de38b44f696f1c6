"""Checks before work: a bad store, runs or output path, a file
that is not UTF-8 text, a float that is not a number, an env asked for what it cannot do. Each
is one line with the right exit status, before any episode is simulated, and writes nothing."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from typer.testing import CliRunner

import sgmorph.collect
from sgmorph.collect import RandomPolicy, collect
from sgmorph.morphology import get_morphology
from sgmorph.outputs import OutputError, check_folder
from sgmorph.rl.training import train_generalist
from sgmorph.sim import MorphEnv
from sgmorph.sim.render import render_design
from sgmorph.store import Store
from sgmorph_cli.app import app
from tests.test_cli_sim import one_line_error

DATASETS = Path(__file__).resolve().parents[1] / "datasets"
UNCREATABLE = Path("/proc/sgmorph-preflight/store")  # /proc takes no new folders, even from root
COLLECT = ["collect", "--env", "halfcheetah", "--morphology", "hc2", "--episodes", "50", "--flush-every", "5",
           "--max-steps", "20"]


@pytest.fixture
def robot_png(tmp_path: Path) -> Path:
    """A real picture, where users give it by mistake as a store or a mapping."""
    return render_design(get_morphology("halfcheetah", "hc2"), [0.4, 0.4], tmp_path / "robot.png")


@pytest.fixture
def simulated(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The episodes collect runs (the real simulation, counted)."""
    calls: list[int] = []
    real = sgmorph.collect.run_episode

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(sgmorph.collect, "run_episode", counted)
    return calls


@pytest.fixture
def trained_store(tmp_path: Path) -> Path:
    root = tmp_path / "trained"
    morph = get_morphology("halfcheetah", "hc2")
    collect(Store(root), morph, [0.4, 0.4], 2, RandomPolicy(morph.dof, 0), seed=0, max_steps=20)
    train_generalist(Store(root), "halfcheetah", iterations=2, seed=0)
    return root


def test_collect_into_a_file_fails_before_the_first_episode(runner: CliRunner, robot_png: Path,
                                                            simulated: list[int]) -> None:
    before = robot_png.read_bytes()
    line = one_line_error(runner.invoke(app, COLLECT + ["--store", str(robot_png)]))
    assert line == f"error: no store at {robot_png}: it is not a folder"
    assert simulated == [] and robot_png.read_bytes() == before


def test_collect_where_no_folder_can_be_made_fails_before_the_first_episode(runner: CliRunner,
                                                                            simulated: list[int]) -> None:
    line = one_line_error(runner.invoke(app, COLLECT + ["--store", str(UNCREATABLE)]))
    assert line.startswith(f"error: no store at {UNCREATABLE}: cannot write in /proc to create it (")
    assert simulated == []


def test_collect_under_a_file_fails_before_the_first_episode(runner: CliRunner, robot_png: Path,
                                                             simulated: list[int]) -> None:
    line = one_line_error(runner.invoke(app, COLLECT + ["--store", str(robot_png / "store")]))
    assert line == f"error: no store at {robot_png / 'store'}: {robot_png} is a file, not a folder"
    assert simulated == []


STORE_COMMANDS = [
    ["import", str(DATASETS / "hc3b-run.csv"), "--mapping", str(DATASETS / "csv.mapping.yaml")],
    ["train-generalist", "--iterations", "2"],
    ["distill", "--env", "halfcheetah", "--morphology", "hc2", "--design", "random", "--iterations", "2"],
    ["propose", "--env", "halfcheetah", "--particles", "2", "--pso-iters", "1"],
    ["score", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3,0.3"],
    ["landscape", "--env", "halfcheetah", "--morphology", "hc2"],
    ["quickstart", "--designs-per-graph", "1", "--episodes", "1", "--iterations", "2"],
]


@pytest.mark.parametrize("command", STORE_COMMANDS, ids=lambda c: c[0])
def test_every_store_command_names_a_store_that_cannot_be(runner: CliRunner, tmp_path: Path, robot_png: Path,
                                                         command: list[str]) -> None:
    line = one_line_error(runner.invoke(app, command + ["--store", str(robot_png)]))
    assert line == f"error: no store at {robot_png}: it is not a folder"
    line = one_line_error(runner.invoke(app, command + ["--store", str(UNCREATABLE)], catch_exceptions=False))
    assert line.startswith(f"error: no store at {UNCREATABLE}: cannot write in /proc to create it (")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.png"]  # and `landscape.png` was not drawn


@pytest.mark.parametrize("command, option, what", [
    (["coadapt", "--env", "halfcheetah", "--scale", "tiny"], "--runs", "folder of runs"),
    (["report"], "--out", "report folder"),
    (["render", "--env", "halfcheetah", "--morphology", "hc2", "-o"], None, "output folder"),
    (["landscape", "--env", "halfcheetah", "--morphology", "hc2", "-o"], None, "output folder"),
], ids=["coadapt", "report", "render", "landscape"])
def test_run_and_output_folders_are_checked_first(runner: CliRunner, tmp_path: Path, robot_png: Path,
                                                  trained_store: Path, command: list[str], option: str | None,
                                                  what: str) -> None:
    bad = robot_png if option else robot_png / "map.png"  # for a picture: a file where its folder should be
    args = command + ([option, str(bad)] if option else [str(bad)])
    if command[0] == "landscape":
        args += ["--store", str(trained_store)]
    if command[0] == "report":
        args += ["--runs", str(tmp_path)]  # no runs: the output is checked first all the same
    line = one_line_error(runner.invoke(app, args))
    assert line == f"error: no {what} at {robot_png}: it is not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.png", "trained"]


def test_a_folder_is_checked_without_leaving_anything(tmp_path: Path, robot_png: Path) -> None:
    assert check_folder(tmp_path / "a" / "b", "store", write=True) == tmp_path / "a" / "b"
    assert check_folder(tmp_path, "store", write=True) == tmp_path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.png"]
    with pytest.raises(OutputError, match=r"^/proc: cannot write in the store \("):
        check_folder("/proc", "store", write=True)
    check_folder("/proc", "store")  # reading it is fine


# -- files that are not UTF-8 text ---------------------------------------------------

def test_a_config_that_is_not_text_is_one_line(runner: CliRunner, tmp_path: Path, trained_store: Path) -> None:
    config = tmp_path / "bin.yaml"
    config.write_bytes(bytes(range(128, 256)) * 4)
    for command in (["train-generalist", "--iterations", "2"],
                    ["distill", "--env", "halfcheetah", "--morphology", "hc2", "--design", "random"]):
        line = one_line_error(runner.invoke(app, command + ["--config", str(config), "--store", str(trained_store)]))
        assert line == f"error: {config}: config file is not UTF-8 text (byte 0)"
    assert len(Store(trained_store).models()) == 1


def test_a_picture_as_mapping_is_one_line(runner: CliRunner, tmp_path: Path, robot_png: Path) -> None:
    store = tmp_path / "store"
    line = one_line_error(runner.invoke(app, ["import", str(DATASETS / "hc3b-run.csv"), "--mapping", str(robot_png),
                                              "--store", str(store)]))
    assert line.startswith(f"error: {robot_png}: mapping file is not UTF-8 text (byte ")
    assert not store.exists()


@pytest.mark.parametrize("command", [
    ["propose", "--env", "halfcheetah", "--particles", "2", "--pso-iters", "1"],
    ["distill", "--env", "halfcheetah", "--morphology", "hc2", "--design", "random", "--iterations", "2"],
    ["train-generalist", "--resume", "--iterations", "2"],
], ids=lambda c: c[0])
def test_a_checkpoint_description_that_is_not_text_is_one_line(runner: CliRunner, trained_store: Path,
                                                               command: list[str]) -> None:
    (record,) = Store(trained_store).models()
    meta = trained_store / record["path"] / "model.json"
    meta.write_bytes(b"\xff\xfe" + meta.read_bytes())
    line = one_line_error(runner.invoke(app, command + ["--store", str(trained_store)]))
    assert line == f"error: {meta}: checkpoint description is not UTF-8 text (byte 0)"
    assert len(Store(trained_store).models()) == 1


# -- NaN and infinity in float options -------------------------------------------------

@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN", "infinity"])
def test_gnn_prior_nan_is_a_usage_error_and_makes_no_run(runner: CliRunner, tmp_path: Path, value: str) -> None:
    runs = tmp_path / "runs"
    line = one_line_error(runner.invoke(app, ["coadapt", "--env", "halfcheetah", "--scale", "tiny",
                                              "--gnn-prior", value, "--runs", str(runs)]), status=2)
    assert line == f"error: sgmorph coadapt: Invalid value for '--gnn-prior': must be a finite number, not {float(value)}"
    assert not runs.exists()


def test_a_finite_float_passes_and_the_bad_one_is_named(runner: CliRunner, tmp_path: Path) -> None:
    result = runner.invoke(app, ["coadapt", "--env", "halfcheetah", "--scale", "tiny", "--gnn-prior", "1e-3",
                                 "--gnn-start-fraction", "nan", "--runs", str(tmp_path)])
    line = one_line_error(result, status=2)
    assert "'--gnn-start-fraction': must be a finite number, not nan" in line


# -- the env refuses what it cannot do ------------------------------------------------

@pytest.mark.parametrize("mode", ["human", "rgb", "ansi"])
def test_env_refuses_a_render_mode_it_does_not_have(mode: str) -> None:
    with pytest.raises(ValueError, match=rf"render_mode '{mode}' is not supported; MorphEnv renders 'rgb_array'"):
        MorphEnv(get_morphology("halfcheetah", "hc2"), [0.4, 0.4], render_mode=mode)


def test_env_renders_what_gymnasium_expects() -> None:
    env = MorphEnv(get_morphology("halfcheetah", "hc2"), [0.4, 0.4], render_mode="rgb_array")
    try:
        check_env(env)  # with the render check
        env.reset(seed=0)
        image = env.render()
        assert isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.shape[2] == 3
        assert image.std() > 0  # a picture, not a blank
    finally:
        env.close()
    plain = MorphEnv(get_morphology("halfcheetah", "hc2"), [0.4, 0.4])
    assert plain.render() is None  # no render mode: nothing to render (gymnasium's rule)
    plain.close()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_env_refuses_a_non_finite_action_and_goes_on(bad: float) -> None:
    env = MorphEnv(get_morphology("halfcheetah", "hc2"), [0.4, 0.4])
    try:
        start, _ = env.reset(seed=0)
        with pytest.raises(ValueError, match=r"action \[.*\] is not finite"):
            env.step(np.array([0.0, bad]))
        with pytest.raises(ValueError, match="one value per node: 2, got 3"):
            env.step(np.zeros(3))
        obs, reward, *_ = env.step(np.zeros(2, dtype=np.float32))  # the robot was not touched
        assert np.isfinite(obs).all() and math.isfinite(reward)
        again, _ = env.reset(seed=0)
        assert np.array_equal(again, start)
    finally:
        env.close()

