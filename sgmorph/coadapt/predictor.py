"""The GNN-predictor baseline (paper, "Comparisons and Ablation Study: GNN-Predictor"):
a GNN mapping (G, ξ) to the best episodic return of that design, trained on one datum per
built design, then maximised with PSO per graph in place of the Q-based objective.

Its node inputs are the design features ξ^i; the body layout f^i and the edge features come
from the graph, through the same message passing (sgmorph.nn.gnn.MessagePassing) as the
generalist's, so the ablation compares the two on the same view of the body. Without the
layout, graphs that differ only in where their legs are mounted would be one graph to it:
HalfCheetah hc3b and hc3f are mirror images under a graph automorphism, and hc2's two
thighs are interchangeable."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from sgmorph.measures import best_episodic_return
from sgmorph.store.provenance import PURPOSE_SQL, TRAINING
from sgmorph.store.catalog import sql_str
from sgmorph.design.pinning import PinnedSpace
from sgmorph.design.pso import PSOSettings, optimise_design
from sgmorph.design.selection import rank_order, select_rank
from sgmorph.morphology import Morphology
from sgmorph.nn.gnn import MessagePassing
from sgmorph.nn.graph_batch import GraphBatch, GraphGroup, design_features
from sgmorph.nn.mlp import MLP
from sgmorph.store import Store

FIT_ITERS = 500
"""Full-batch Adam steps of one fit (the dataset has one row per built design)."""


class ReturnPredictor(nn.Module):
    """Message passing over the graph with the design features as node inputs, a per-node
    output MLP, node average: the predicted best return of (G, ξ)."""

    def __init__(self, params_per_node: int, hidden: int = 64, rounds: int = 4) -> None:
        super().__init__()
        self.gnn = MessagePassing(params_per_node, hidden, hidden, rounds)
        self.output = MLP(hidden, (64, 64), 1)

    def forward(self, batch: GraphBatch) -> Tensor:
        """Predicted value [transitions] (one transition per (G, ξ))."""
        return batch.node_mean(self.output(self.gnn(batch.x, batch)).squeeze(-1))


def design_batch(items: Sequence[tuple[Morphology, np.ndarray]]) -> GraphBatch:
    """One GraphBatch of designs (grouped by graph); node inputs: the design features ξ^i only."""
    groups = []
    for morphology, designs in items:
        feats = design_features(morphology.design_space, torch.as_tensor(np.atleast_2d(designs), dtype=torch.float32))
        m, n = feats.shape[:2]
        groups.append(GraphGroup(morphology.graph, feats.new_zeros(m, 0), feats.new_zeros(m, n, 0), feats))
    return GraphBatch.from_groups(groups)


def fit_predictor(data: Sequence[tuple[Morphology, np.ndarray, float]], seed: int) -> tuple[ReturnPredictor, float, float]:
    """Fit a fresh predictor to (G, ξ, best return) rows by MSE on standardised returns;
    returns it and the (mean, std) to undo the standardisation."""
    torch.manual_seed(seed)
    model = ReturnPredictor(data[0][0].design_space.params_per_node)
    batch = design_batch([(m, x) for m, x, _ in data])
    y = torch.tensor([r for _, _, r in data], dtype=torch.float32)
    mean, std = float(y.mean()), float(y.std()) if len(y) > 1 else 1.0
    std = std if std > 1e-8 else 1.0
    target = (y - mean) / std
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(FIT_ITERS):
        loss = (model(batch) - target).square().mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return model, mean, std


def best_returns(store: Store, graphs: Sequence[Morphology]) -> list[tuple[Morphology, np.ndarray, float]]:
    """The predictor's dataset: one (G, ξ, performance) per stored design, its performance the
    paper's best episodic return over its training episodes."""
    data = []
    for m in graphs:
        rows = store.query(
            'SELECT any_value(design) AS design, list("return") AS returns FROM episodes '
            f"WHERE family = {sql_str(m.family)} AND morphology = {sql_str(m.id)} AND {PURPOSE_SQL} = {sql_str(TRAINING)} "
            "GROUP BY design_id ORDER BY design_id")
        data += [(m, np.asarray(r["design"], dtype=np.float64), best_episodic_return(r["returns"])) for r in rows]
    return data


def predictor_ranking(store: Store, graphs: Sequence[Morphology], particles: int, pso_iters: int,
                      seed: int) -> tuple[list[dict[str, Any]], int]:
    """rank_by_predictor on the store's designs (best_returns)."""
    return rank_by_predictor(best_returns(store, graphs), graphs, particles, pso_iters, seed)


def rank_by_predictor(data: Sequence[tuple[Morphology, np.ndarray, float]], graphs: Sequence[Morphology],
                      particles: int, pso_iters: int, seed: int) -> tuple[list[dict[str, Any]], int]:
    """PSO per graph of a predictor fitted to (G, ξ, performance) rows: rows (morphology, design,
    score) best first and the selected rank (rank selection, as for SG-MOrph)."""
    model, mean, std = fit_predictor(data, seed)
    model.eval()
    rows = []
    for k, morphology in enumerate(graphs):
        @torch.no_grad()
        def objective(designs: np.ndarray, m: Morphology = morphology) -> np.ndarray:
            return (model(design_batch([(m, designs)])) * std + mean).numpy().astype(np.float64)

        result = optimise_design(objective, PinnedSpace(morphology.design_space, {}),
                                 PSOSettings(particles, pso_iters, seed + k))
        rows.append({"morphology": morphology, "design": result.design, "score": result.score})
    ranked = [rows[i] for i in rank_order([r["score"] for r in rows])]
    return ranked, select_rank(len(ranked), "rank", np.random.default_rng(seed))
