"""The same updates, objective, checkpoints and co-adaptation on a CUDA GPU. Runs only
where torch sees a CUDA device; the CPU path is the same code with device="cpu" (test_device.py).
The update loops run under torch's sync debug mode: an operation that makes the host wait for
the GPU inside them is an error."""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

import pytest
import torch

if not torch.cuda.is_available():
    pytest.skip("no CUDA device: torch sees none", allow_module_level=True)

from sgmorph.coadapt import coadapt  # noqa: E402
from sgmorph.coadapt.plan import RUN_FILE  # noqa: E402
from sgmorph.collect import RandomPolicy, collect  # noqa: E402
from sgmorph.config import LearningConfig  # noqa: E402
from sgmorph.design.advisor import pool_objectives  # noqa: E402
from sgmorph.morphology import get_morphology  # noqa: E402
from sgmorph.nn.device import CPU, describe_device, generator_on, resolve_device  # noqa: E402
from sgmorph.nn.precision import resolve_precision  # noqa: E402
from sgmorph.rl.models import load_generalist, load_specialist, model_folder, save_model  # noqa: E402
from sgmorph.rl.graph_sac import Generalist  # noqa: E402
from sgmorph.rl.sac import Specialist  # noqa: E402
from sgmorph.rl.specialist_policy import SpecialistPolicy  # noqa: E402
from sgmorph.rl.training import family_replay  # noqa: E402
from sgmorph.rl.updates import to_floats  # noqa: E402
from sgmorph.store import Store  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_coadapt import micro  # noqa: E402
from test_coadapt_resume import Stop, check_complete, stop_after  # noqa: E402

GPU = resolve_device("cuda")
SMALL = {"sac": {"hidden": [32, 32], "precision": "float32"},
         "graph_sac": {"hidden_state": 16, "message_size": 16, "rounds": 2, "output_hidden": [32],
                       "batch_per_graph": 32, "graphs_per_batch": 2, "precision": "float32"}}


class no_host_sync:
    """Inside: an operation that synchronises the host with the GPU raises (torch's sync debug mode)."""

    def __enter__(self) -> None:
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")

    def __exit__(self, *exc: object) -> None:
        torch.cuda.set_sync_debug_mode("default")


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    root = tmp_path_factory.mktemp("cuda") / "store"
    for k, mid in enumerate(("cr3", "cr4")):
        m = get_morphology("crawler", mid)
        collect(Store(root), m, "random", 2, RandomPolicy(m.dof, seed=k), seed=k, max_steps=40)
    return Store(root)


def test_auto_picks_the_gpu_and_its_native_precision() -> None:
    assert resolve_device("auto") == GPU == torch.device("cuda:0")
    native = torch.cuda.is_bf16_supported(including_emulation=False)
    assert resolve_precision("auto", GPU) == ("bfloat16" if native else "tf32")
    assert resolve_precision("float32", GPU) == "float32"
    assert describe_device(GPU).startswith("cuda:0 (")


@pytest.mark.parametrize("precision", ["float32", "auto"])
def test_the_specialist_learns_on_the_gpu_without_waiting_for_it(store: Store, precision: str) -> None:
    config = LearningConfig.from_dict({**SMALL, "sac": {**SMALL["sac"], "precision": precision}})
    torch.manual_seed(0)
    policy = SpecialistPolicy(Specialist(11, 3, config.sac, GPU), 0, seed=1)
    t = store.load_transitions("crawler", "cr3")
    policy.add(t.obs_global, t.obs_nodes, t.action, t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated)
    assert policy.replay.obs.device == GPU
    batch = policy.replay.sample(64, policy.generator)
    first = to_floats(policy.specialist.update(batch))
    with no_host_sync():
        for _ in range(200):
            stats = policy.specialist.update(batch)
    assert to_floats(stats)["q_loss"] < first["q_loss"]  # it fits the fixed batch
    assert all(p.device == GPU for p in policy.specialist.actor.parameters())
    action = policy.act(t.obs_global.new_zeros(11).numpy())
    assert action.shape == (3,) and abs(action).max() <= 1


def test_the_generalist_learns_on_the_gpu_without_waiting_for_it(store: Store) -> None:
    config = LearningConfig.from_dict(SMALL)
    replay, _ = family_replay(store, "crawler", device=GPU)
    assert all(b.device == GPU for b in replay.buckets)
    torch.manual_seed(0)
    gen = Generalist(2, config.graph_sac, GPU)
    rng, generator = random.Random(0), generator_on(GPU, 0)

    def step() -> dict[str, torch.Tensor]:
        return gen.update(replay.sample(32, 2, rng=rng, generator=generator))

    before = [p.detach().clone() for p in gen.critic.parameters()]
    for _ in range(20):  # every layout of the batch's two graphs is built (and cached) once
        step()
    with no_host_sync():
        for _ in range(100):
            stats = step()
    assert all(torch.isfinite(torch.tensor(v)) for v in to_floats(stats).values())
    assert all(p.device == GPU for p in gen.critic.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, gen.critic.parameters()))


def test_the_objective_on_the_gpu_is_the_objective_on_the_cpu(store: Store, tmp_path: Path) -> None:
    config = LearningConfig.from_dict(SMALL)
    torch.manual_seed(0)
    gen_id = save_model(store, "generalist", Generalist(2, config.graph_sac, GPU), {"family": "crawler"}, config)
    folder = model_folder(store, {"path": f"checkpoints/{gen_id}"})
    cr3 = get_morphology("crawler", "cr3")
    designs = cr3.design_space.sample(80, seed=0)
    scores = {}
    for device in (CPU, GPU):
        gen, meta = load_generalist(folder, morphology=cr3, device=device)
        (objective,) = pool_objectives(gen, store, [cr3], start_states=16, seed=0, device=device)
        assert objective.device == device and meta["device"].startswith("cuda:0")
        scores[device.type] = objective.evaluate(designs)
    torch.testing.assert_close(torch.as_tensor(scores["cuda"].score), torch.as_tensor(scores["cpu"].score),
                               rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(torch.as_tensor(scores["cuda"].uncertainty),
                               torch.as_tensor(scores["cpu"].uncertainty), rtol=1e-3, atol=1e-5)


def test_a_gpu_checkpoint_loads_on_the_cpu_and_back(store: Store) -> None:
    config = LearningConfig.from_dict(SMALL)
    torch.manual_seed(0)
    policy = SpecialistPolicy(Specialist(11, 3, config.sac, GPU), 0, seed=1)
    t = store.load_transitions("crawler", "cr3")
    policy.add(t.obs_global, t.obs_nodes, t.action, t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated)
    policy.train(5)
    model_id = save_model(store, "specialist", policy.specialist, {"family": "crawler", "morphology": "cr3"}, config)
    folder = model_folder(store, {"path": f"checkpoints/{model_id}"})
    on_cpu, meta = load_specialist(folder, CPU)
    back, _ = load_specialist(folder, GPU)
    assert meta["device"] == describe_device(GPU)
    for name, value in policy.specialist.tensors().items():
        torch.testing.assert_close(on_cpu.tensors()[name], value.cpu(), rtol=0, atol=0)
        torch.testing.assert_close(back.tensors()[name], value, rtol=0, atol=0)
    for group in back.optimizer.param_groups:
        for p in group["params"]:
            state = back.optimizer.state[p]  # a defaultdict: an empty state would pass all() unseen
            assert p.device == GPU and state and all(v.device == GPU for v in state.values())
    batch = policy.replay.sample(32, generator_on(GPU, 2))
    torch.manual_seed(3)
    expected = to_floats(policy.specialist.update(batch))
    torch.manual_seed(3)
    assert to_floats(back.update(batch)) == pytest.approx(expected, rel=1e-6)  # the same step resumed


def test_a_tiny_coadapt_runs_on_the_gpu_and_resumes_on_the_cpu(tmp_path: Path) -> None:
    spec = micro("sgmorph", episodes_per_design=3)
    with pytest.raises(Stop):
        coadapt(tmp_path, spec, progress=stop_after(6), threads=1, device=GPU)
    result = coadapt(tmp_path, spec, threads=1, device=CPU)
    root = tmp_path / spec.run_id
    check_complete(Store(root), spec, result)
    assert json.loads((root / RUN_FILE).read_text())["devices"] == [describe_device(GPU), "cpu"]
    assert result["devices"] == [describe_device(GPU), "cpu"]
