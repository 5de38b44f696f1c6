"""--device on the CPU: the setting resolves or is refused before any work, the device
is recorded, checkpoints round-trip through device-aware loading, and update loops that read
their losses from the device once report the losses of reading them after every update."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from sgmorph.coadapt import coadapt
from sgmorph.coadapt.learner import GeneralistLearner
from sgmorph.coadapt.plan import RUN_FILE, open_run
from sgmorph.coadapt.results import record_device, run_results
from sgmorph.collect import RandomPolicy, collect
from sgmorph.config import LearningConfig
from sgmorph.morphology import get_morphology
from sgmorph.nn.checkpoint import load_checkpoint, load_meta
from sgmorph.nn.device import CPU, DeviceError, describe_device, resolve_device
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.models import load_generalist, load_specialist, model_folder, save_model
from sgmorph.rl.replay import ReplayBuffer
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.rl.updates import to_floats
from sgmorph.store import Store
from sgmorph_cli.app import app

sys.path.insert(0, str(Path(__file__).parent))
from test_coadapt import micro  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CUDA_COUNT = torch.cuda.device_count() if torch.cuda.is_available() else 0
no_cuda = pytest.mark.skipif(CUDA_COUNT > 0, reason="checks the refusal on a machine without a CUDA device")
SMALL = {"sac": {"hidden": [16]}, "graph_sac": {"hidden_state": 8, "message_size": 8, "rounds": 2,
                                                 "output_hidden": [16], "batch_per_graph": 16}}
SMALL_SET = [arg for k, v in (("graph_sac.hidden_state", 8), ("graph_sac.message_size", 8), ("graph_sac.rounds", 2),
                              ("graph_sac.output_hidden", "[16]"), ("graph_sac.batch_per_graph", 16), ("sac.hidden", "[16]"))
             for arg in ("--set", f"{k}={v}")]


def test_each_setting_resolves_to_the_device_torch_sees() -> None:
    assert resolve_device("cpu") == CPU and resolve_device(" CPU ") == CPU
    assert resolve_device("auto") == (torch.device("cuda:0") if CUDA_COUNT else CPU)
    for word in ("gpu", "cuda:x", "cuda:-1", "cpu:0", ""):
        with pytest.raises(ValueError, match="auto|cpu|cuda|cuda:N"):
            resolve_device(word)
    if CUDA_COUNT == 0:
        for setting in ("cuda", "cuda:0", "cuda:3"):
            with pytest.raises(DeviceError, match="^no CUDA device: torch sees none$"):
                resolve_device(setting)
    else:
        assert resolve_device("cuda") == torch.device("cuda:0")
        with pytest.raises(DeviceError, match=f"cuda:{CUDA_COUNT}: torch sees {CUDA_COUNT}"):
            resolve_device(f"cuda:{CUDA_COUNT}")


COMMANDS = {
    "train-generalist": ["train-generalist", "--env", "crawler"],
    "distill": ["distill", "--env", "crawler", "--morphology", "cr3", "--design", "random"],
    "collect --policy sac": ["collect", "--env", "crawler", "--morphology", "cr3", "--policy", "sac", "--episodes", "1"],
    "propose": ["propose", "--env", "crawler"],
    "score": ["score", "--env", "crawler", "--morphology", "cr3", "--design", "0.3,0.1,0.4,-0.2,0.5,0.0"],
    "landscape": ["landscape", "--env", "crawler", "--morphology", "cr3"],
    "coadapt": ["coadapt", "--env", "crawler", "--scale", "tiny"],
}


@no_cuda
@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("device", ["cuda", "cuda:1"])
def test_a_cuda_device_that_is_not_there_is_one_line_before_any_work(command: str, device: str, tmp_path: Path) -> None:
    # the store and the runs folder do not exist: a command that did any work would say so instead
    where = ["--runs", str(tmp_path / "runs")] if command == "coadapt" else ["--store", str(tmp_path / "store")]
    out = ["-o", str(tmp_path / "map.png")] if command == "landscape" else []
    result = CliRunner().invoke(app, [*COMMANDS[command], *where, *out, "--device", device, "--json"])
    assert result.exit_code == 1, result.output
    assert result.stderr.strip() == "error: no CUDA device: torch sees none" and result.stdout == ""
    assert list(tmp_path.iterdir()) == []


def test_a_word_that_is_no_device_is_a_usage_error(tmp_path: Path) -> None:
    for args in (["train-generalist", "--env", "crawler", "--device", "gpu"],
                 ["collect", "--env", "crawler", "--morphology", "cr3", "--device", "cpu"]):
        result = CliRunner().invoke(app, [*args, "--store", str(tmp_path / "store")])
        assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1, result.output
        assert "--device" in result.stderr
    assert list(tmp_path.iterdir()) == []


@no_cuda
def test_the_installed_command_refuses_cuda_in_one_line(tmp_path: Path) -> None:
    sgmorph = Path(sys.executable).parent / "sgmorph"
    proc = subprocess.run([str(sgmorph), "coadapt", "--env", "halfcheetah", "--scale", "tiny",
                           "--runs", str(tmp_path / "runs"), "--device", "cuda"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == ["error: no CUDA device: torch sees none"]
    assert not (tmp_path / "runs").exists()


@pytest.fixture
def store(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    morph = get_morphology("crawler", "cr3")
    collect(Store(root), morph, "random", 2, RandomPolicy(morph.dof, seed=0), seed=0, max_steps=30)
    return root


def test_the_device_is_printed_apart_from_the_json_and_recorded_with_the_model(store: Path) -> None:
    runner = CliRunner()
    trained = runner.invoke(app, ["train-generalist", "--env", "crawler", "--iterations", "3", "--seed", "0",
                                  "--device", "cpu", "--store", str(store), "--json", *SMALL_SET])
    assert trained.exit_code == 0, trained.output
    (result,) = json.loads(trained.stdout)  # stdout holds the JSON and nothing else
    assert "device: cpu" in trained.stderr.splitlines()
    st = Store(store)
    (row,) = st.models()
    assert row["model_id"] == result["model_id"] and json.loads(row["extra"])["device"] == "cpu"
    assert load_meta(model_folder(st, row))["device"] == "cpu"
    assert st.query("SELECT json_extract_string(extra, '$.device') AS d FROM models") == [{"d": "cpu"}]

    scored = runner.invoke(app, ["score", "--env", "crawler", "--morphology", "cr3", "--design", "0.3,0.1,0.4,-0.2,0.5,0.0",
                                 "--start-states", "4", "--store", str(store), "--json"])  # --device auto
    assert scored.exit_code == 0, scored.output
    assert json.loads(scored.stdout)[0]["model"] == result["model_id"]
    assert ("device: cuda:0" if CUDA_COUNT else "device: cpu") in scored.stderr


def test_checkpoints_round_trip_through_device_aware_loading(store: Path) -> None:
    torch.manual_seed(0)
    config = LearningConfig.from_dict(SMALL)
    st = Store(store)
    spec = Specialist(11, 3, config.sac, CPU)
    buf = ReplayBuffer(11, 3, 100, CPU)
    buf.add(torch.randn(50, 11), torch.rand(50, 3), torch.randn(50), torch.randn(50, 11), torch.zeros(50))
    for _ in range(3):
        spec.update(buf.sample(16))
    model_id = save_model(st, "specialist", spec, {"family": "crawler", "morphology": "cr3"}, config)
    folder = model_folder(st, next(r for r in st.models() if r["model_id"] == model_id))
    tensors, meta = load_checkpoint(folder, device="cpu")
    assert meta["device"] == "cpu" and all(t.device == CPU for t in tensors.values())
    again, _ = load_specialist(folder, device=CPU)
    for name, t in spec.tensors().items():  # weights, targets and Adam moments and steps
        torch.testing.assert_close(again.tensors()[name], t, rtol=0, atol=0)
    elsewhere = Specialist(11, 3, config.sac, torch.device("meta"))  # a device other than the one that saved it
    with warnings.catch_warnings():  # weights copied onto meta parameters are no-ops; the Adam state is moved
        warnings.simplefilter("ignore", UserWarning)
        elsewhere.load_tensors(spec.tensors())
    for model in (again, elsewhere):
        params = [p for group in model.optimizer.param_groups for p in group["params"]]
        assert all(model.optimizer.state[p] for p in params)  # every parameter has its Adam state back
        assert all(v.device == p.device for p in params for v in model.optimizer.state[p].values())
    batch = buf.sample(16, torch.Generator().manual_seed(1))
    torch.manual_seed(5)
    first = to_floats(spec.update(batch))
    torch.manual_seed(5)
    assert to_floats(again.update(batch)) == first  # the same step from the same state

    gen = Generalist(1, config.graph_sac, CPU)
    gen_id = save_model(st, "generalist", gen, {"family": "crawler"}, config)
    loaded, gen_meta = load_generalist(model_folder(st, {"path": f"checkpoints/{gen_id}"}), device=CPU)
    assert gen_meta["device"] == "cpu" and loaded.device == CPU
    for name, t in gen.tensors().items():
        torch.testing.assert_close(loaded.tensors()[name], t, rtol=0, atol=0)


def test_losses_read_once_after_many_updates_are_those_read_after_each(store: Path) -> None:
    config = LearningConfig.from_dict(SMALL)
    transitions = Store(store).load_transitions("crawler", "cr3")

    def specialist_policy() -> SpecialistPolicy:
        torch.manual_seed(0)
        policy = SpecialistPolicy(Specialist(11, 3, config.sac, CPU), 0, seed=1)
        t = transitions
        policy.add(t.obs_global, t.obs_nodes, t.action, t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated)
        torch.manual_seed(2)
        return policy

    once = specialist_policy().train(12)
    stepped = specialist_policy()
    each = [stepped.train(1) for _ in range(12)]
    assert once == each[-1] and set(once) == {"q_loss", "policy_loss", "q"}
    assert len({e["q_loss"] for e in each}) == 12  # twelve different updates, the last one reported

    def learner() -> GeneralistLearner:
        torch.manual_seed(0)
        gl = GeneralistLearner(Store(store), "crawler", config, "test", seed=3, device=CPU)
        gl.restore()
        torch.manual_seed(4)
        return gl

    first = learner()
    gnn_once = first.train(6, None, 2)
    second = learner()
    gnn_each = [second.train(1, None, 2) for _ in range(6)]
    assert gnn_once == gnn_each[-1] and first.updates == second.updates == 6


def test_coadapt_records_its_devices_and_a_run_with_another_device_resumes(tmp_path: Path) -> None:
    spec = micro("sgmorph")
    result = coadapt(tmp_path, spec, threads=1, device=CPU)
    root = tmp_path / spec.run_id
    assert json.loads((root / RUN_FILE).read_text())["devices"] == ["cpu"] and result["devices"] == ["cpu"]
    st = Store(root)
    assert {load_meta(model_folder(st, r))["device"] for r in st.models()} == {"cpu"}
    record_device(root, describe_device(torch.device("meta")))  # as a session on another device would
    record_device(root, describe_device(CPU))  # a device already listed is not listed twice
    open_run(tmp_path, spec)  # the devices are no setting: the same run
    again = coadapt(tmp_path, spec, threads=1, device=CPU)
    assert again["devices"] == ["cpu", "meta"] and again["episodes"] == result["episodes"]
    assert run_results(root)["devices"] == ["cpu", "meta"]
