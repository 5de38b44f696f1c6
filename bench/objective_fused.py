"""Benchmark: what fusing layers could still buy the design objective on a CPU with oneDNN,
the bound behind docs/decisions.md ("The objective's float32 floor on an AVX-512 AMD CPU").

bench.objective's evaluation (80 designs x 256 start states, hc6) computed the most fused way
torch's oneDNN operators allow, beside Objective.evaluate and bench.objective's reference in
the same run, interleaved: each layer one oneDNN call with its activation fused into it (tanh
or ReLU post-op), the message net on the concatenated [h^j, e] and the processing net on
[x, f, m̂, h] as the reference lays them out (bench.graph_sac_update.PlainGNN), round 0 without
its zero products, each twin its own pass (no stacking copies), the last layer in float32,
`--designs-per-pass` designs x all start states per pass. Its float32 scores must agree with
the reference's (< 1e-4); the bfloat16 variant multiplies the hidden layers in bfloat16, as
`--precision bfloat16` does, and reports its largest deviation from the reference.

    python -m bench.objective_fused [--repeats 5] [--threads 2] [--designs-per-pass 8]
"""

from __future__ import annotations

import json
import os
import statistics

import torch
from torch import Tensor

from bench.args import arguments
from bench.graph_sac_update import PlainGNN
from bench.objective import plain_networks, reference, timed
from sgmorph.design.objective import DEFAULT_CHUNK, Objective
from sgmorph.morphology import Morphology, load_family
from sgmorph.nn.activations import tanh
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.nn.onednn import onednn_linear
from sgmorph.rl.graph_sac import Generalist


class FusedGNN:
    """A PlainGNN's forward with fused oneDNN layers, hidden layers in `dtype`, last in float32."""

    def __init__(self, plain: PlainGNN, dtype: torch.dtype) -> None:
        def cast(t: Tensor) -> Tensor:
            return t.detach().to(dtype)

        self.hidden, self.rounds, self.dtype = plain.hidden, plain.rounds, dtype
        self.process_w, self.process_b = cast(plain.process.weight), cast(plain.process.bias)
        self.message_w, self.message_b = cast(plain.message.weight), cast(plain.message.bias)
        first, second, last = plain.output[0], plain.output[2], plain.output[4]
        # round 0's parts of the weights, as their own (contiguous) tensors: oneDNN runs a slow
        # kernel on a strided weight
        self.first_message_w = self.message_w[:, plain.hidden:].contiguous()
        self.first_process_w = self.process_w[:, : -plain.hidden].contiguous()
        self.output = [(cast(first.weight), cast(first.bias)), (cast(second.weight), cast(second.bias))]
        self.head_w, self.head_b = last.weight.detach(), last.bias.detach()

    def __call__(self, x: Tensor, src: Tensor, dst: Tensor, edge_attr: Tensor) -> Tensor:
        x, edge_attr, n = x.to(self.dtype), edge_attr.to(self.dtype), x.shape[0]
        # round 0 (h = 0): messages of the edge features alone, no product with h
        m = onednn_linear(edge_attr, self.first_message_w, self.message_b, "tanh")
        m_hat = m.new_zeros(n, self.hidden).index_add_(0, dst, m)
        h = onednn_linear(torch.cat([x, m_hat], -1), self.first_process_w, self.process_b, "tanh")
        for _ in range(self.rounds - 1):
            message_input = torch.cat([h.index_select(0, src), edge_attr], -1)
            m = onednn_linear(message_input, self.message_w, self.message_b, "tanh")
            m_hat = m.new_zeros(n, self.hidden).index_add_(0, dst, m)
            h = onednn_linear(torch.cat([x, m_hat, h], -1), self.process_w, self.process_b, "tanh")
        for w, b in self.output:
            h = onednn_linear(h, w, b, "relu")
        return onednn_linear(h.float(), self.head_w, self.head_b, "none")


@torch.inference_mode()
def fused_scores(policy: FusedGNN, twins: list[FusedGNN], morphology: Morphology, designs: Tensor,
                 s0_global: Tensor, s0_nodes: Tensor, per_pass: int) -> Tensor:
    """Scores [P] as the reference computes them, `per_pass` designs x all start states per pass."""
    features = design_features(morphology.design_space, designs)
    scores = []
    for p0 in range(0, features.shape[0], per_pass):
        batch = GraphBatch.from_design_grid(morphology.graph, features[p0:p0 + per_pass], s0_global, s0_nodes)
        st = batch.structure
        graph = (st.src, st.dst, st.edge_attr)
        mean = policy(torch.cat([batch.x, st.node_attr], -1), *graph)[:, 0]
        x = torch.cat([batch.x, tanh(mean).unsqueeze(-1), st.node_attr], dim=-1)
        q = torch.stack([twin(x, *graph)[:, 0] for twin in twins])
        scores.append(q.reshape(len(twins), -1, s0_global.shape[0], morphology.dof).mean(-1).min(0).values.mean(-1))
    return torch.cat(scores)


def main() -> None:
    args = arguments(__doc__, repeats=5, threads=2, designs_per_pass=DEFAULT_CHUNK // 256)
    if not torch.backends.mkldnn.is_available():
        raise SystemExit("error: this torch has no oneDNN (torch.backends.mkldnn), which this benchmark measures")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    m = load_family("halfcheetah").morphology("hc6")
    gen = Generalist(m.design_space.params_per_node)
    policy, twins = plain_networks(gen)
    designs = torch.as_tensor(m.design_space.sample(80, seed=0))
    g = torch.Generator().manual_seed(0)
    s0_global, s0_nodes = torch.randn(256, 5, generator=g), torch.randn(256, m.dof, 2, generator=g)
    variants = {}
    for precision, dtype in (("float32", torch.float32), ("bfloat16", torch.bfloat16)):
        obj = Objective(gen, m, s0_global, s0_nodes, DEFAULT_CHUNK, precision)
        nets = FusedGNN(policy, dtype), [FusedGNN(t, dtype) for t in twins]
        variants[f"Objective.evaluate {precision}"] = lambda obj=obj: torch.as_tensor(obj.evaluate(designs).score).float()
        variants[f"fused {precision}"] = lambda nets=nets: fused_scores(*nets, m, designs, s0_global, s0_nodes,
                                                                        args.designs_per_pass)

    def run_reference() -> Tensor:
        return reference(policy, twins, m, designs, s0_global, s0_nodes)

    for call in (run_reference, *variants.values()):
        call()  # warm-up (thread pool, allocator, oneDNN kernels)
    times: dict[str, list[float]] = {"reference": []} | {name: [] for name in variants}
    deviation = {name: 0.0 for name in variants}
    for _ in range(args.repeats):  # interleaved, so that load from other processes hits all alike
        t, ref = timed(run_reference)
        times["reference"].append(t)
        for name, call in variants.items():
            t, scores = timed(call)
            times[name].append(t)
            deviation[name] = max(deviation[name], float((scores - ref).abs().max()))
    for name, error in deviation.items():
        assert "float32" not in name or error < 1e-4, f"{name}: scores differ from the reference's by {error}"
    med = {k: statistics.median(v) for k, v in times.items()}
    print(json.dumps({
        "threads": torch.get_num_threads(), "load_average": os.getloadavg(),
        "designs_per_pass": args.designs_per_pass, "median_s": med,
        "speedup_vs_reference": {k: round(med["reference"] / v, 2) for k, v in med.items() if k != "reference"},
        "fused_vs_objective": {p: round(med[f"Objective.evaluate {p}"] / med[f"fused {p}"], 2)
                               for p in ("float32", "bfloat16")},
        "max_abs_deviation_from_reference": deviation, "score_std_over_designs": float(ref.std()),
        "all_s": times,
    }, indent=2))


if __name__ == "__main__":
    main()
