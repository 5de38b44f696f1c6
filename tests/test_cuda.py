"""The same updates, objective, checkpoints and co-adaptation on a CUDA GPU. Runs only where
torch sees a CUDA device; the CPU path is the same code with device="cpu" (test_device.py).

One update on the GPU is the same update on the CPU from identical weights, batch and noise,
in float32 within UPDATE_TOL; a resumed step gives the parameters the uninterrupted step
gives; the real training loops run under torch's sync debug mode and make the host wait for
the GPU only where they read their losses."""

from __future__ import annotations

import json
import random
import sys
import warnings
from pathlib import Path
from typing import Callable

import pytest
import torch

if not torch.cuda.is_available():
    pytest.skip("no CUDA device: torch sees none", allow_module_level=True)

from sgmorph.coadapt import coadapt  # noqa: E402
from sgmorph.coadapt.plan import RUN_FILE  # noqa: E402
from sgmorph.collect import RandomPolicy, collect  # noqa: E402
from sgmorph.config import LearningConfig  # noqa: E402
from sgmorph.coadapt.learner import GeneralistLearner  # noqa: E402
from sgmorph.design.advisor import SearchSettings, pool_objectives  # noqa: E402
from sgmorph.design.gradient import gradient_ascent  # noqa: E402
from sgmorph.design.objective import CUDA_CHUNK  # noqa: E402
from sgmorph.design.pinning import PinnedSpace  # noqa: E402
from sgmorph.morphology import get_morphology  # noqa: E402
from sgmorph.nn.device import CPU, describe_device, generator_on, resolve_device  # noqa: E402
from sgmorph.nn.precision import resolve_precision  # noqa: E402
from sgmorph.rl.distill import sample_imagined_states  # noqa: E402
from sgmorph.rl.models import load_generalist, load_specialist, model_folder, save_model  # noqa: E402
from sgmorph.rl.graph_sac import Generalist  # noqa: E402
from sgmorph.rl.replay import Batch, transitions_of  # noqa: E402
from sgmorph.rl.sac import Specialist  # noqa: E402
from sgmorph.rl.specialist_policy import SpecialistPolicy  # noqa: E402
from sgmorph.rl.training import family_replay, imagined_states  # noqa: E402
from sgmorph.rl.updates import to_floats  # noqa: E402
from sgmorph.store import Store  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_coadapt import micro  # noqa: E402
from test_coadapt_resume import Stop, check_complete, stop_after  # noqa: E402
from test_twin_critics import F_IN, SHAPE, SeparateTwins, mixed_batch  # noqa: E402

GPU = resolve_device("cuda")
SMALL = {"sac": {"hidden": [32, 32], "precision": "float32"},
         "graph_sac": {"hidden_state": 16, "message_size": 16, "rounds": 2, "output_hidden": [32],
                       "batch_per_graph": 32, "graphs_per_batch": 2, "precision": "float32"}}


UPDATE_TOL = {"rtol": 1e-4, "atol": 1e-5}
"""GPU against CPU after one float32 update: the sums run in another order there (cuBLAS,
atomic index_add_), about 1e-6 relative; one Adam step moves a weight by up to its learning
rate, so a lost or misplaced term shows far above this."""


class no_host_sync:
    """Inside: an operation that synchronises the host with the GPU raises (torch's sync debug mode)."""

    def __enter__(self) -> None:
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")

    def __exit__(self, *exc: object) -> None:
        torch.cuda.set_sync_debug_mode("default")


class host_syncs:
    """Counts the operations inside that make the host wait for the GPU (sync debug mode "warn")."""

    def __enter__(self) -> "host_syncs":
        torch.cuda.synchronize()
        self._caught = warnings.catch_warnings(record=True)
        self.warnings = self._caught.__enter__()
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        return self

    def __exit__(self, *exc: object) -> None:
        torch.cuda.set_sync_debug_mode("default")
        self._caught.__exit__(*exc)

    @property
    def count(self) -> int:
        return sum("synchroniz" in str(w.message) for w in self.warnings)


@pytest.fixture
def same_noise(monkeypatch: pytest.MonkeyPatch) -> Callable[[], None]:
    """The policies' Gaussian noise drawn from one CPU stream whatever the device; calling the
    result restarts the stream, so two updates on two devices see the same noise."""
    stream = torch.Generator()

    def randn_like(t: torch.Tensor, **_: object) -> torch.Tensor:
        return torch.randn(t.shape, generator=stream).to(device=t.device, dtype=t.dtype)

    def restart() -> None:
        stream.manual_seed(7)

    monkeypatch.setattr(torch, "randn_like", randn_like)
    return restart


def assert_same_tensors(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], **tol: float) -> None:
    assert a.keys() == b.keys()
    for name in a:
        torch.testing.assert_close(a[name].cpu(), b[name].cpu(), msg=lambda m, n=name: f"{n}: {m}", **tol)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    root = tmp_path_factory.mktemp("cuda") / "store"
    for k, mid in enumerate(("cr3", "cr4")):
        m = get_morphology("crawler", mid)
        collect(Store(root), m, "random", 2, RandomPolicy(m.dof, seed=k), seed=k, max_steps=40)
    return Store(root)


def gpu_specialist(store: Store, config: LearningConfig) -> SpecialistPolicy:
    """A specialist of crawler/cr3 on the GPU (seeded), its replay filled with the store's transitions."""
    torch.manual_seed(0)
    policy = SpecialistPolicy(Specialist(11, 3, config.sac, GPU), 0, seed=1)
    t = store.load_transitions("crawler", "cr3")
    policy.add(t.obs_global, t.obs_nodes, t.action, t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated)
    return policy


def test_auto_picks_the_gpu_and_tf32() -> None:
    assert resolve_device("auto") == GPU == torch.device("cuda:0")
    assert torch.cuda.current_device() == 0
    tf32 = torch.cuda.get_device_capability(GPU) >= (8, 0)
    assert resolve_precision("auto", GPU) == ("tf32" if tf32 else "float32")
    assert resolve_precision("float32", GPU) == "float32"
    assert describe_device(GPU).startswith("cuda:0 (")


def test_one_specialist_update_on_the_gpu_is_the_update_on_the_cpu(same_noise: Callable[[], None]) -> None:
    config = LearningConfig.from_dict(SMALL)
    torch.manual_seed(0)
    on_cpu = Specialist(11, 3, config.sac, CPU)
    on_gpu = Specialist(11, 3, config.sac, GPU)
    on_gpu.load_tensors(on_cpu.tensors())
    g = torch.Generator().manual_seed(1)
    rows = [torch.randn(256, 11, generator=g), torch.rand(256, 3, generator=g) * 2 - 1, torch.randn(256, generator=g),
            torch.randn(256, 11, generator=g), (torch.rand(256, generator=g) < 0.1).float()]
    losses = []
    for spec in (on_cpu, on_gpu):
        same_noise()
        losses.append(to_floats(spec.update(Batch(*(r.to(spec.device) for r in rows)))))
    assert losses[1] == pytest.approx(losses[0], rel=UPDATE_TOL["rtol"], abs=UPDATE_TOL["atol"])
    assert_same_tensors(on_gpu.tensors(), on_cpu.tensors(), **UPDATE_TOL)


def test_one_generalist_update_on_the_gpu_is_the_update_on_the_cpu(store: Store,
                                                                     same_noise: Callable[[], None]) -> None:
    config = LearningConfig.from_dict(SMALL)
    torch.manual_seed(0)
    on_cpu = Generalist(2, config.graph_sac, CPU)
    on_gpu = Generalist(2, config.graph_sac, GPU)
    on_gpu.load_tensors(on_cpu.tensors())
    buckets = [family_replay(store, "crawler", device=d)[0].buckets for d in (CPU, GPU)]
    g = torch.Generator().manual_seed(2)
    idx = [torch.randint(len(b), (32,), generator=g) for b in buckets[0]]
    for gen, on in zip((on_cpu, on_gpu), buckets):
        same_noise()
        gen.update(transitions_of(on, [i.to(gen.device) for i in idx]))
    assert_same_tensors(on_gpu.tensors(), on_cpu.tensors(), **UPDATE_TOL)


def test_the_stacked_twins_on_the_gpu_equal_two_separate_networks() -> None:
    from sgmorph.nn.gnn import GraphQ
    from sgmorph.nn.graph_batch import GraphBatch, graph_structure

    torch.manual_seed(0)
    separate, fused = SeparateTwins(F_IN, SHAPE).to(GPU), GraphQ(F_IN, SHAPE).to(GPU)
    fused.load_state_dict(separate.state_dict())
    on_cpu, action = mixed_batch()
    batch, action = GraphBatch(on_cpu.x.to(GPU), graph_structure(on_cpu.structure.layout, GPU)), action.to(GPU)
    with torch.no_grad():
        torch.testing.assert_close(fused(batch, action), separate(batch, action), rtol=0, atol=1e-6)


def test_the_real_update_loops_wait_for_the_gpu_only_to_read_their_losses(store: Store) -> None:
    config = LearningConfig.from_dict(SMALL)
    policy = gpu_specialist(store, config)
    policy.train(3)  # cuBLAS and the allocator set themselves up
    with host_syncs() as syncs:
        metrics = policy.train(200)
    assert metrics and syncs.count <= 1, [str(w.message) for w in syncs.warnings]  # the one read of the losses

    learner = GeneralistLearner(store, "crawler", LearningConfig.from_dict(SMALL), "gpu", 0, GPU)
    learner.restore()
    design = store.load_transitions("crawler", "cr3").design[0]
    key = learner.refresh(get_morphology("crawler", "cr3"), design.double().numpy())
    learner.train(3, key, 2)
    with host_syncs() as syncs:  # new layouts included: their index tensors go up without a wait
        metrics = learner.train(100, key, 2)
    assert metrics and syncs.count <= 1, [str(w.message) for w in syncs.warnings]


@pytest.mark.parametrize("precision", ["float32", "auto"])
def test_the_specialist_learns_on_the_gpu_without_waiting_for_it(store: Store, precision: str) -> None:
    policy = gpu_specialist(store, LearningConfig.from_dict({**SMALL, "sac": {**SMALL["sac"], "precision": precision}}))
    assert policy.replay.obs.device == GPU
    batch = policy.replay.sample(64, policy.generator)
    first = to_floats(policy.specialist.update(batch))
    with no_host_sync():
        for _ in range(200):
            stats = policy.specialist.update(batch)
    assert to_floats(stats)["q_loss"] < first["q_loss"]  # it fits the fixed batch
    assert all(p.device == GPU for p in policy.specialist.actor.parameters())
    action = policy.act(torch.zeros(11).numpy())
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
        (objective,) = pool_objectives(gen, store, [cr3], SearchSettings(start_states=16, seed=0), device=device)
        assert objective.device == device and meta["device"].startswith("cuda:0")
        scores[device.type] = objective.evaluate(designs)
    assert objective.chunk_transitions == CUDA_CHUNK
    ascent = gradient_ascent(objective, PinnedSpace(cr3.design_space, {}), starts=80, steps=3)  # the scores' layout
    assert torch.isfinite(torch.as_tensor(ascent.final_scores)).all()
    torch.testing.assert_close(torch.as_tensor(scores["cuda"].score), torch.as_tensor(scores["cpu"].score),
                               rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(torch.as_tensor(scores["cuda"].uncertainty),
                               torch.as_tensor(scores["cpu"].uncertainty), rtol=1e-3, atol=1e-5)


def test_a_gpu_checkpoint_loads_on_the_cpu_and_back(store: Store) -> None:
    config = LearningConfig.from_dict(SMALL)
    policy = gpu_specialist(store, config)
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
    for spec in (policy.specialist, back):  # the same step, uninterrupted and resumed
        torch.manual_seed(3)
        spec.update(batch)
    assert_same_tensors(back.tensors(), policy.specialist.tensors(), rtol=1e-6, atol=1e-7)  # Adam state included


def test_a_distillation_on_the_gpu_copies_the_rows_it_draws_there(store: Store) -> None:
    t = store.load_transitions("crawler", "cr3")
    states = imagined_states(t, 50, generator_on(GPU, 4), GPU)
    expected = sample_imagined_states(t.to(GPU), 50, generator_on(GPU, 4))  # every row up, drawn there
    assert states.obs_global.device == GPU
    for name in ("obs_global", "obs_nodes", "action"):
        torch.testing.assert_close(getattr(states, name), getattr(expected, name), rtol=0, atol=0)


def test_a_tiny_coadapt_runs_on_the_gpu_and_resumes_on_the_cpu(tmp_path: Path) -> None:
    spec = micro("sgmorph", episodes_per_design=3)
    with pytest.raises(Stop):
        coadapt(tmp_path, spec, progress=stop_after(6), threads=1, device=GPU)
    root = tmp_path / spec.run_id
    saved = "SELECT model_id, json_extract_string(extra, '$.device') AS device FROM models"
    on_gpu = {r["model_id"]: r["device"] for r in Store(root).query(saved)}
    assert on_gpu and set(on_gpu.values()) == {describe_device(GPU)}  # what the GPU phase saved, it trained there
    result = coadapt(tmp_path, spec, threads=1, device=CPU)
    check_complete(Store(root), spec, result)
    on_cpu = {r["model_id"]: r["device"] for r in Store(root).query(saved) if r["model_id"] not in on_gpu}
    assert on_cpu and set(on_cpu.values()) == {"cpu"}
    assert json.loads((root / RUN_FILE).read_text())["devices"] == [describe_device(GPU), "cpu"]
    assert result["devices"] == [describe_device(GPU), "cpu"]
