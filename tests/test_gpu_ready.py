"""What the CUDA path needs that a CPU can check: the layout cache of a paper-scale replay,
cached index tensors that serve autograd after inference, the GPU's precision and current
device, the objective's chunk and the rows a distillation copies."""

from __future__ import annotations

import random
from typing import Iterator

import numpy as np
import pytest
import torch

from sgmorph.config import GraphSACConfig
from sgmorph.design.gradient import gradient_ascent
from sgmorph.design.objective import CUDA_CHUNK, DEFAULT_CHUNK, Objective, default_chunk
from sgmorph.design.pinning import PinnedSpace
from sgmorph.morphology import load_family
from sgmorph.nn.device import CPU, generator_on, resolve_device
from sgmorph.nn.graph_batch import design_features, graph_structure
from sgmorph.nn.precision import cuda_capability, matmul_precision, resolve_precision
from sgmorph.rl.distill import sample_imagined_states
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import Bucket, GraphReplay
from sgmorph.rl.training import imagined_states
from sgmorph.store import Transitions

PAPER_BUCKETS = 114
"""(G, ξ) buckets of a paper-scale run's generalist: 2 designs of each of the 7 graphs, then 100 new designs."""
SMALL = GraphSACConfig(hidden_state=16, message_size=16, rounds=2, output_hidden=(32,), precision="float32")


def bucket(morphology, design: np.ndarray, rows: int, g: torch.Generator) -> Bucket:
    """A bucket of `rows` random transitions of one (G, ξ)."""
    n = morphology.dof
    return Bucket(key=f"{morphology.id}/{design.tolist()}", graph=morphology.graph,
                  design_features=design_features(morphology.design_space, design),
                  obs_global=torch.randn(rows, 5, generator=g), obs_nodes=torch.randn(rows, n, 2, generator=g),
                  action=torch.rand(rows, n, generator=g) * 2 - 1, reward=torch.randn(rows, generator=g),
                  next_obs_global=torch.randn(rows, 5, generator=g),
                  next_obs_nodes=torch.randn(rows, n, 2, generator=g), terminated=torch.zeros(rows))


def test_a_paper_scale_replay_finds_its_batch_layouts_cached() -> None:
    family = load_family("halfcheetah")
    graphs = list(family.morphologies)
    assert len(graphs) == 7
    g, rng = torch.Generator().manual_seed(0), random.Random(0)
    morphologies = [graphs[k % 7] if k < 14 else rng.choice(graphs) for k in range(PAPER_BUCKETS)]
    replay = GraphReplay([bucket(m, m.design_space.sample(seed=k), 4, g) for k, m in enumerate(morphologies)])
    c = GraphSACConfig()

    def layout(current: int, rng: random.Random) -> tuple:
        """The layout of the batch sample() makes: the buckets choose() draws, ordered by_graph."""
        chosen = replay.choose(c.graphs_per_batch, current, rng)
        return tuple((replay.buckets[chosen[k]].graph, c.batch_per_graph) for k in replay.by_graph(chosen))

    for seed in range(20):
        t = replay.sample(c.batch_per_graph, c.graphs_per_batch, current=seed, rng=random.Random(seed))
        assert t.batch.structure.layout == layout(seed, random.Random(seed))
    graph_structure.cache_clear()
    for update in range(20_000):  # the current design changes every 100 updates, as one per episode
        graph_structure(layout((update // 100) % PAPER_BUCKETS, rng))
    info = graph_structure.cache_info()
    assert info.maxsize == 512
    assert info.hits / (info.hits + info.misses) >= 0.95, info


def test_a_batch_holds_the_rows_drawn_grouped_by_graph() -> None:
    family, g = load_family("halfcheetah"), torch.Generator().manual_seed(1)
    hc2, hc6 = family.morphology("hc2"), family.morphology("hc6")
    buckets = [bucket(m, m.design_space.sample(seed=k), 50, g) for k, m in enumerate((hc6, hc2, hc6, hc2))]
    replay = GraphReplay(buckets)
    assert replay.by_graph([1, 0, 3, 2]) == [1, 3, 0, 2]  # hc6 (first among the buckets), then hc2
    for seed in range(5):
        t = replay.sample(3, 4, current=3, rng=random.Random(seed), generator=torch.Generator().manual_seed(seed))
        assert [graph for graph, _ in t.batch.structure.layout] == [hc6.graph, hc6.graph, hc2.graph, hc2.graph]
        chosen, rows = replay.choose(4, 3, random.Random(seed)), torch.Generator().manual_seed(seed)
        idx = [torch.randint(len(buckets[i]), (3,), generator=rows) for i in chosen]  # drawn in the order chosen
        expected = torch.cat([buckets[chosen[k]].reward[idx[k]] for k in replay.by_graph(chosen)])
        torch.testing.assert_close(t.reward, expected, rtol=0, atol=0)


def test_designs_scored_then_ascended_on_the_same_layout() -> None:
    hc3 = load_family("halfcheetah").morphology("hc3b")
    torch.manual_seed(0)
    generalist = Generalist(hc3.design_space.params_per_node, SMALL)
    g = torch.Generator().manual_seed(0)
    objective = Objective(generalist, hc3, torch.randn(16, 5, generator=g), torch.randn(16, hc3.dof, 2, generator=g))
    designs = hc3.design_space.sample(4, seed=0)
    graph_structure.cache_clear()
    scores = objective.evaluate(designs).score  # 4 designs x 16 states under inference mode: the ascent's layout
    result = gradient_ascent(objective, PinnedSpace(hc3.design_space, {}), starts=4, steps=3, lr=0.05)
    assert graph_structure.cache_info().hits > 0  # the ascent met the layout cached by the scores
    assert np.isfinite(scores).all() and np.isfinite(result.final_scores).all()
    assert not np.allclose(result.finals, result.finals[0])


@pytest.fixture
def two_gpus(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[int]]:
    """torch sees two CUDA devices, cuda:0 before Ampere (7.0) and cuda:1 a Hopper (9.0); the
    devices torch is told to make current are listed. The process's TF32 setting is restored."""
    current: list[int] = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.cuda, "set_device", current.append)
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda d=None: {0: (7, 0), 1: (9, 0)}[d.index])
    tf32 = torch.backends.cuda.matmul.allow_tf32
    cuda_capability.cache_clear()
    yield current
    cuda_capability.cache_clear()
    torch.backends.cuda.matmul.allow_tf32 = tf32


def test_a_chosen_gpu_becomes_the_current_device(two_gpus: list[int]) -> None:
    assert resolve_device("cuda:1") == torch.device("cuda:1") and two_gpus == [1]
    assert resolve_device("auto") == torch.device("cuda:0") and two_gpus == [1, 0]
    assert resolve_device("cuda") == torch.device("cuda:0") and two_gpus == [1, 0, 0]
    assert resolve_device("cpu") == CPU and two_gpus == [1, 0, 0]


def test_auto_on_a_gpu_is_tf32_where_the_chosen_gpu_has_it(two_gpus: list[int]) -> None:
    assert resolve_precision("auto", torch.device("cuda:1")) == "tf32"
    assert resolve_precision("auto", torch.device("cuda:0")) == "float32"  # no TF32 before Ampere
    assert resolve_precision("bfloat16", torch.device("cuda:1")) == "bfloat16"
    assert resolve_precision("float32", torch.device("cuda:1")) == "float32"
    assert resolve_precision("auto", CPU) in ("bfloat16", "float32")


def test_the_gpu_product_mode_is_a_process_setting_torch_can_read(two_gpus: list[int]) -> None:
    hopper = torch.device("cuda:1")
    with matmul_precision("auto", hopper):
        assert torch.get_float32_matmul_precision() == "high"  # TF32, read the way torch.compile reads it
        assert torch.backends.cuda.matmul.allow_tf32
    assert torch.get_float32_matmul_precision() == "high"  # set for the process, not undone per update
    for _ in range(3):
        with matmul_precision("float32", hopper):
            assert torch.get_float32_matmul_precision() == "highest"
    assert torch.backends.mkldnn.matmul.fp32_precision != "tf32"  # the CPU's products are left alone


def test_the_objective_chunk_follows_the_device() -> None:
    assert default_chunk(CPU) == DEFAULT_CHUNK
    assert default_chunk(torch.device("cuda:0")) == CUDA_CHUNK >= 80 * 256  # a PSO iteration in one pass
    hc3 = load_family("halfcheetah").morphology("hc3b")
    s0 = torch.zeros(256, 5), torch.zeros(256, hc3.dof, 2)
    objective = Objective(Generalist(hc3.design_space.params_per_node, SMALL), hc3, *s0)
    assert objective.chunk_transitions == DEFAULT_CHUNK
    assert Objective(objective.generalist, hc3, *s0, chunk_transitions=64).chunk_transitions == 64


def test_a_distillation_copies_only_the_imagined_states() -> None:
    g = torch.Generator().manual_seed(0)
    m, n = 500, 4
    fields = dict(obs_global=torch.randn(m, 5, generator=g), obs_nodes=torch.randn(m, n, 2, generator=g),
                  action=torch.randn(m, n, generator=g))
    t = Transitions(**{f: fields.get(f, torch.zeros(m)) for f in Transitions.__dataclass_fields__})
    states = imagined_states(t, 64, generator_on(CPU, 3), CPU)
    expected = sample_imagined_states(t, 64, generator_on(CPU, 3))  # the same rows as before, same stream
    assert len(states) == 64
    for name in ("obs_global", "obs_nodes", "action"):
        torch.testing.assert_close(getattr(states, name), getattr(expected, name), rtol=0, atol=0)
    assert len(imagined_states(t, 10_000, None, CPU)) == m
