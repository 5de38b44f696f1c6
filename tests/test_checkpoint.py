"""Checkpoints round-trip through safetensors + JSON, and loading never unpickles code."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import pytest
import torch

from sgmorph.config import LearningConfig, load_config
from sgmorph.morphology import get_morphology
from sgmorph.nn.checkpoint import WEIGHTS, CheckpointError, load_checkpoint, save_checkpoint
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import find_model, load_generalist, model_folder, save_model
from sgmorph.rl.sac import Specialist
from sgmorph.rl.replay import ReplayBuffer
from sgmorph.rl.updates import to_floats
from sgmorph.store import Store

SMALL = {"graph_sac": {"hidden_state": 8, "message_size": 8, "rounds": 2, "output_hidden": [16]}, "sac": {"hidden": [16]}}


class RunsCode:
    """Unpickling this calls os.system, which would create the marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (os.system, (f"touch {self.marker}",))


def test_specialist_round_trips_with_optimiser_state(tmp_path: Path) -> None:
    torch.manual_seed(0)
    config = LearningConfig.from_dict(SMALL)
    spec = Specialist(9, 2, config.sac)
    buf = ReplayBuffer(9, 2, 100)
    buf.add(torch.randn(50, 9), torch.rand(50, 2), torch.randn(50), torch.randn(50, 9), torch.zeros(50))
    for _ in range(3):
        spec.update(buf.sample(16))
    save_checkpoint(tmp_path / "m", spec.tensors(), {"kind": "specialist", "config": config.to_dict()})
    tensors, meta = load_checkpoint(tmp_path / "m")
    again = Specialist(9, 2, LearningConfig.from_dict(meta["config"]).sac)
    again.load_tensors(tensors)
    obs = torch.randn(5, 9)
    torch.testing.assert_close(again.policy(obs), spec.policy(obs))
    torch.testing.assert_close(again.q(obs, torch.zeros(5, 2), target=True), spec.q(obs, torch.zeros(5, 2), target=True))
    batch = buf.sample(16, torch.Generator().manual_seed(1))
    torch.manual_seed(5)
    first = to_floats(spec.update(batch))
    torch.manual_seed(5)
    assert to_floats(again.update(batch)) == pytest.approx(first)  # same weights and Adam moments: same step
    assert meta["config"] == config.to_dict()


def test_generalist_round_trips(tmp_path: Path) -> None:
    config = LearningConfig.from_dict(SMALL)
    gen = Generalist(2, config.graph_sac)
    save_checkpoint(tmp_path / "g", gen.tensors(), {"kind": "generalist"})
    tensors, _ = load_checkpoint(tmp_path / "g")
    again = Generalist(2, config.graph_sac)
    again.load_tensors(tensors)
    for a, b in zip(gen.actor.parameters(), again.actor.parameters()):
        torch.testing.assert_close(a, b)
    with pytest.raises(CheckpointError, match="exists already"):
        save_checkpoint(tmp_path / "g", gen.tensors(), {})


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path: Path) -> None:
    config = LearningConfig.from_dict(SMALL)
    folder = save_checkpoint(tmp_path / "bad", Generalist(2, config.graph_sac).tensors(), {"kind": "generalist"})
    marker = tmp_path / "pwned"
    (folder / WEIGHTS).write_bytes(pickle.dumps(RunsCode(marker)))
    with pytest.raises(CheckpointError, match="not a safetensors file"):
        load_checkpoint(folder)
    torch.save({"x": RunsCode(marker)}, folder / WEIGHTS)  # a torch pickle archive under the weights name
    with pytest.raises(CheckpointError, match="not a safetensors file"):
        load_checkpoint(folder)
    assert not marker.exists()


def test_config_file_and_overrides(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("graph_sac:\n  iterations: 7\nsac:\n  hidden: [32, 32]\n")
    config = load_config(path, ["distill.actor_lr=0.01", "graph_sac.alpha=0.02"])
    assert config.graph_sac.iterations == 7 and config.sac.hidden == (32, 32)
    assert config.distill.actor_lr == 0.01 and config.graph_sac.alpha == 0.02
    assert config.sac.gamma == 0.975 and config.graph_sac.actor_lr == 5e-4  # paper defaults elsewhere
    assert LearningConfig.from_dict(config.to_dict()) == config
    assert load_config(None, ["sac.actor_lr=1e-4"]).sac.actor_lr == 1e-4  # YAML reads 1e-4 as text
    assert load_config(None, ["graph_sac.rounds=2"], base=config).graph_sac.iterations == 7  # on top of a base
    from sgmorph.config import ConfigError

    for bad in (["graph_sac.nope=1"], ["sac.batch_size=big"], ["oops"]):
        with pytest.raises(ConfigError):
            load_config(None, bad)
    for text, message in (("graph_sac:\n  iterations: [1, 2\nx: 3\n", "not valid JSON/YAML at line 3, column 2"),
                          ("graph_sac:\n  iteratons: 5\n", "unknown key 'graph_sac.iteratons'"),
                          ("graph_sac: 5\n", "config graph_sac: expected a mapping")):
        path.write_text(text)
        with pytest.raises(ConfigError, match=f"^{path}: .*{message}") as err:
            load_config(path)
        assert "\n" not in str(err.value)  # one line


def test_a_generalist_loaded_for_a_morphology_must_fit_its_design(tmp_path: Path) -> None:
    config = LearningConfig.from_dict(SMALL)
    store = Store(tmp_path)
    model_id = save_model(store, "generalist", Generalist(1, config.graph_sac), {"family": "halfcheetah"}, config)
    folder = model_folder(store, find_model(store, "generalist", "halfcheetah", model_id))
    assert load_generalist(folder)[0].actor.training  # to resume training
    gen, meta = load_generalist(folder, morphology=get_morphology("halfcheetah", "hc3b"))
    assert meta["model_id"] == model_id and not gen.actor.training and not gen.critic.training
    with pytest.raises(CheckpointError, match=f"generalist {model_id} takes 1 design values per node, crawler has 2"):
        load_generalist(folder, morphology=get_morphology("crawler", "cr3"))


def test_a_generalist_without_its_input_layout_is_refused_with_a_line_to_retrain(tmp_path: Path) -> None:
    """A generalist saved before the body-layout inputs (no input_layout in model.json) cannot be
    read as one that sees the body: propose says which model and to retrain it, exit 1."""
    import json

    from typer.testing import CliRunner

    from sgmorph.collect import RandomPolicy, collect
    from sgmorph_cli.app import app

    config = LearningConfig.from_dict(SMALL)
    store = Store(tmp_path)
    m = get_morphology("halfcheetah", "hc2")
    collect(store, m, "random", episodes=1, policy=RandomPolicy(m.dof, seed=0), seed=0, max_steps=3)
    model_id = save_model(store, "generalist", Generalist(1, config.graph_sac), {"family": "halfcheetah"}, config)
    folder = model_folder(store, find_model(store, "generalist", "halfcheetah", model_id))
    meta = json.loads((folder / "model.json").read_text())
    assert meta["shapes"]["input_layout"]["body"] == ["mount", "lateral", "rest_angle", "depth"]
    del meta["shapes"]["input_layout"]
    (folder / "model.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=f"generalist {model_id} was saved without an input layout"):
        load_generalist(folder)
    result = CliRunner().invoke(app, ["propose", "--env", "halfcheetah", "--store", str(tmp_path),
                                      "--particles", "2", "--pso-iters", "1"])
    assert result.exit_code == 1 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and model_id in result.stderr and "retrain" in result.stderr
