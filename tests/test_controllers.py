"""Controllers to take home: collect --policy sac saves its specialist, collect --policy specialist
runs a stored one, and export writes an ONNX policy that onnxruntime runs with sgmorph's actions."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sgmorph.config import LearningConfig
from sgmorph.morphology import get_morphology
from sgmorph.nn.checkpoint import load_meta
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import find_model, load_specialist, model_folder, save_model
from sgmorph.rl.sac import Specialist
from sgmorph.sim import MorphEnv
from sgmorph.store import Store
from sgmorph_cli.app import app

CR3 = get_morphology("crawler", "cr3")
DESIGN = "0.3,-0.2,0.4,0.1,0.25,0.0"
SAC = ["collect", "--env", "crawler", "--morphology", "cr3", "--design", DESIGN, "--policy", "sac",
       "--episodes", "2", "--max-steps", "20", "--train-iters", "3", "--seed", "5", "--json"]


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A store with one specialist that `collect --policy sac` trained, and collect's JSON."""
    root = tmp_path_factory.mktemp("controllers") / "store"
    result = invoke(*SAC, "--store", str(root))
    assert result.exit_code == 0, result.output
    return root, json.loads(result.stdout)


def test_collect_sac_saves_and_registers_its_specialist(trained) -> None:
    root, shown = trained
    store = Store(root)
    record = find_model(store, "specialist", "crawler", model_id=shown["model_id"])
    assert (record["kind"], record["morphology"], record["design_id"]) == ("specialist", "cr3", shown["design_id"])
    meta = load_meta(model_folder(store, record))
    assert meta["collected"] == shown["episode_ids"] and meta["trained_by"] == "collect"
    assert meta["design"] == shown["design"] and meta["train_iters"] == 3
    specialist, _ = load_specialist(model_folder(store, record))
    torch.manual_seed(5)  # collect seeds torch with --seed before it makes the specialist
    fresh = Specialist(specialist.obs_dim, specialist.action_dim, specialist.config)
    # it was trained: its actor is not the fresh one collect started from
    assert any(not torch.equal(a, b) for a, b in zip(specialist.actor.parameters(), fresh.actor.parameters()))


def test_collect_no_save_registers_nothing(tmp_path: Path) -> None:
    result = invoke(*SAC, "--no-save", "--episodes", "1", "--store", str(tmp_path))
    assert result.exit_code == 0, result.output
    assert "model_id" not in json.loads(result.stdout)
    assert Store(tmp_path).models() == []


def run_stored(root: Path, model_id: str, *extra: str) -> list[dict]:
    """collect --policy specialist; the steps of its episodes, in order."""
    result = invoke("collect", "--env", "crawler", "--morphology", "cr3", "--policy", "specialist", "--model", model_id,
                    "--episodes", "1", "--max-steps", "25", "--seed", "9", "--store", str(root), "--json", *extra)
    assert result.exit_code == 0, result.output
    (episode,) = json.loads(result.stdout)["episode_ids"]
    return Store(root).query('SELECT "observation.global" AS g, "observation.nodes" AS n, action, reward FROM steps '
                             f"WHERE episode_id = '{episode}' ORDER BY frame_index")


def test_a_saved_specialist_runs_deterministically_and_returns_the_same_episode_twice(trained) -> None:
    root, shown = trained
    first = run_stored(root, shown["model_id"], "--deterministic")
    second = run_stored(root, shown["model_id"], "--deterministic")
    assert len(first) == 25 and first == second
    rows = Store(root).query("SELECT design, policy, provenance FROM episodes ORDER BY created_at DESC LIMIT 1")
    assert rows[0]["design"] == shown["design"] and rows[0]["policy"] == "specialist"  # the model's design by default
    assert json.loads(rows[0]["provenance"])["model"] == shown["model_id"]
    # the actions are the specialist's mean actions at the stored observations
    specialist, _ = load_specialist(model_folder(Store(root), find_model(Store(root), "specialist", "", shown["model_id"])))
    obs = torch.from_numpy(np.array([np.concatenate([s["g"], np.ravel(s["n"])]) for s in first], dtype=np.float32))
    np.testing.assert_allclose(specialist.act(obs, deterministic=True).numpy(), [s["action"] for s in first], atol=1e-6)
    sampled = run_stored(root, shown["model_id"])
    assert sampled == run_stored(root, shown["model_id"]) and sampled != first  # seeded samples, not the mean


@pytest.mark.parametrize("extra, code, message", [
    (["--policy", "specialist"], 2, "needs --model"),
    (["--model", "x"], 2, "needs --policy specialist"),
    (["--deterministic"], 2, "--deterministic needs --policy specialist"),
    (["--policy", "specialist", "--model", "nope"], 1, "no model 'nope'"),
])
def test_stored_specialist_errors_are_one_line(trained, extra, code, message) -> None:
    root, _ = trained
    result = invoke("collect", "--env", "crawler", "--morphology", "cr3", "--store", str(root), *extra)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == code and len(lines) == 1 and message in lines[0], result.output


def test_a_specialist_of_another_morphology_is_refused(trained) -> None:
    root, shown = trained
    result = invoke("collect", "--env", "crawler", "--morphology", "cr4", "--policy", "specialist", "--model",
                    shown["model_id"], "--design", "random", "--store", str(root))
    assert result.exit_code == 1 and "specialist of crawler/cr3, not of crawler/cr4" in result.output


def test_export_round_trip_through_onnxruntime(trained, tmp_path: Path) -> None:
    import onnxruntime

    root, shown = trained
    out = tmp_path / "deploy" / "policy.onnx"
    out.parent.mkdir()  # export makes no folders
    result = invoke("export", "--model", shown["model_id"], "--format", "onnx", "-o", str(out),
                    "--store", str(root), "--json")
    assert result.exit_code == 0, result.output
    written = json.loads(result.stdout)
    assert written["onnx"] == str(out) and written["sidecar"] == str(out.with_suffix(".json"))
    store = Store(root)
    specialist, _ = load_specialist(model_folder(store, find_model(store, "specialist", "", shown["model_id"])))
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    # real observations of the robot and wide random ones
    env = MorphEnv(CR3, shown["design"])
    real = [env.reset(seed=0)[0]]
    rng = np.random.default_rng(0)
    for _ in range(30):
        real.append(env.step(rng.uniform(-1, 1, CR3.dof))[0])
    env.close()
    obs = np.concatenate([np.array(real), rng.normal(0, 3, (200, specialist.obs_dim))]).astype(np.float32)
    (onnx_action,) = session.run(["action"], {"observation": obs})
    expected = specialist.act(torch.from_numpy(obs), deterministic=True).numpy()
    assert onnx_action.shape == expected.shape == (231, CR3.dof)
    np.testing.assert_allclose(onnx_action, expected, atol=1e-5, rtol=0)
    assert np.abs(expected).max() > 0.05  # the actions are not all zero


def test_the_sidecar_builds_the_observation_from_raw_states(trained, tmp_path: Path) -> None:
    from sgmorph.sim.bullet import pybullet as p

    root, shown = trained
    out = tmp_path / "policy.onnx"
    assert invoke("export", "--model", shown["model_id"], "-o", str(out), "--store", str(root)).exit_code == 0
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["model_id"] == shown["model_id"] and side["design"] == shown["design"]
    assert side["onnx"]["file"] == "policy.onnx" and side["action"]["size"] == CR3.dof
    layout = side["observation"]["layout"]
    assert [e["index"] for e in layout] == list(range(side["observation"]["size"])) == list(range(5 + 2 * CR3.dof))
    assert side["action"]["max_torque"] == CR3.motor["max_torque"]
    assert [n["node"] for n in side["action"]["nodes"]] == list(CR3.graph.nodes)
    # raw states straight from the simulator, scaled as the sidecar says, give the env's observation
    env = MorphEnv(CR3, shown["design"])
    env.reset(seed=1)
    for _ in range(10):
        obs = env.step(np.full(CR3.dof, 0.7))[0]
    states = p.getJointStates(env._robot, list(range(3 + CR3.dof)), physicsClientId=env._client)
    q, qd = np.array([s[0] for s in states]), np.array([s[1] for s in states])
    raw = {"torso.height": q[1] - side["observation"]["start_height"], "torso.x_velocity": qd[0],
           "torso.pitch": q[2], "torso.pitch_rate": qd[2], "torso.z_velocity": qd[1]}
    for i, node in enumerate(CR3.graph.nodes):
        raw[f"{node}.position"], raw[f"{node}.velocity"] = q[3 + i], qd[3 + i]
    env.close()
    built = np.array([e["scale"] * raw[e["name"]] for e in layout], dtype=np.float32)
    np.testing.assert_allclose(built, obs, atol=1e-6)


def test_export_errors_are_one_line(trained, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root, shown = trained
    base = ["export", "--model", shown["model_id"], "--store", str(root)]
    assert "must end in .onnx" in invoke(*base, "-o", str(tmp_path / "p.pt")).output
    # each with -o in tmp_path, so that the last assertion sees a file any of them wrote
    assert invoke(*base, "--format", "tflite", "-o", str(tmp_path / "p.onnx")).exit_code == 2
    assert "no model 'nope'" in invoke("export", "--model", "nope", "-o", str(tmp_path / "p.onnx"),
                                       "--store", str(root)).output
    monkeypatch.setitem(sys.modules, "onnx", None)  # as if the onnx extra were not installed
    result = invoke(*base, "-o", str(tmp_path / "p.onnx"))
    assert result.exit_code == 1 and "pip install 'sgmorph[onnx]'" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())  # nothing written by any of them


def test_a_generalist_is_not_taken_for_a_specialist(trained, tmp_path: Path) -> None:
    root, _ = trained
    copy = tmp_path / "store"
    shutil.copytree(root, copy)
    generalist = save_model(Store(copy), "generalist", Generalist(1), {"family": "crawler", "morphologies": ["cr3"]},
                            LearningConfig())
    for args in (["collect", "--env", "crawler", "--morphology", "cr3", "--policy", "specialist"],
                 ["export", "-o", str(tmp_path / "p.onnx")]):
        result = invoke(*args, "--model", generalist, "--store", str(copy))
        assert result.exit_code == 1 and f"model {generalist} is a generalist, not a specialist" in result.output
        assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "p.onnx").exists()
