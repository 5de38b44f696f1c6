"""The design objective o(ξ, G) of the paper (section "Morphology Optimization", Eq. mopt).

    o(ξ, G) = E_{s0} [ 1/N Σ_i Q_i(s0, a, ξ, G) ],   a_i = tanh(mean of π_i(s0, ξ, G))

The expectation runs over the states the objective is given: by default step-0
observations of stored episodes of the same graph, whatever their design (paper, Appendix
"Continuous Design Optimization"; sgmorph.design.advisor.objective_states can add states
along stored trajectories). `Objective` evaluates it for many designs at once: all designs
x all states go through the generalist's policy and twin critic in batched forward passes,
chunked so that each pass stays small (about `chunk_transitions` transitions, by default
the device's: default_chunk), without autograd.

The twin Q heads are combined per state by `twin` ("min", the pessimistic twin as
Graph-SAC's own policy loss uses it, or "mean"); a design's uncertainty is the twin gap,
max_k Q_k - min_k Q_k averaged over the states. Its score is `conservative_score`: the
objective less `gap_penalty` twin gaps, so that a design the two heads disagree on ranks
below one they agree on.

`Objective.differentiable` gives the same value with autograd, for gradient ascent on ξ.
The objective computes on the device of its start states, which must be the generalist's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from sgmorph.config import DEFAULT_GAP_PENALTY, DEFAULT_TWIN, PRECISIONS, TWIN_REDUCTIONS
from sgmorph.errors import AdvisorError
from sgmorph.morphology import Morphology
from sgmorph.nn.device import CPU
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.nn.precision import matmul_precision, resolve_precision

DEFAULT_CHUNK = 2048
"""Transitions per forward pass on the CPU (measured in bench/objective.py)."""
CUDA_CHUNK = 32768
"""Transitions per forward pass on a CUDA GPU: a GPU pass of the CPU's size is bound by its
kernel launches, so a PSO iteration (80 designs x 256 start states) is one pass there."""


def default_chunk(device: torch.device) -> int:
    """Transitions per forward pass of the objective on `device` (DEFAULT_CHUNK or CUDA_CHUNK)."""
    return CUDA_CHUNK if device.type == "cuda" else DEFAULT_CHUNK

def search_precision(precision: str | None = None, device: torch.device = CPU) -> str:
    """float32 or bfloat16 (or tf32 on a GPU) for a precision setting of the design search on
    `device` (auto, float32, bfloat16; None or auto: bfloat16 where the device multiplies
    bfloat16 natively, sgmorph.nn.precision). Only the networks' hidden products change;
    reported scores are always float32."""
    precision = precision or "auto"
    try:
        return resolve_precision(precision, device)
    except ValueError:
        raise AdvisorError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}") from None


class GeneralistNets(Protocol):
    """What the objective needs of a generalist (sgmorph.rl.graph_sac.Generalist has it)."""

    def policy(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        """(mean, log_std) [nodes] of every node's pre-tanh Gaussian."""
        ...

    def critic(self, batch: GraphBatch, action: Tensor) -> Tensor:
        """Node-level Q values [K, nodes] of the K twin heads for per-node actions [nodes]."""
        ...


class DesignHeadNets:
    """A generalist's policy with its design head in place of the twin critic (one head, so
    the twin gap is 0): the objective then averages the Monte-Carlo returns-to-go the head
    predicts at (s0, π(s0), ξ) instead of Q (SearchSettings.head "mc")."""

    def __init__(self, generalist: GeneralistNets, head: torch.nn.Module) -> None:
        self.generalist, self.head = generalist, head

    def policy(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        return self.generalist.policy(batch)

    def critic(self, batch: GraphBatch, action: Tensor) -> Tensor:
        return self.head(batch, action)


def scoring_nets(generalist: GeneralistNets, head: str) -> GeneralistNets:
    """What the objective reads: the generalist itself (head "q") or its design head ("mc")."""
    if head == "q":
        return generalist
    design_head = getattr(generalist, "design_head", None)
    if design_head is None:
        raise AdvisorError("this generalist has no design head to score with (--head mc): "
                           "train it with `--set graph_sac.mc_head=true`")
    return DesignHeadNets(generalist, design_head)


@dataclass(frozen=True)
class ObjectiveValues:
    """P designs: score [P] (conservative_score of Eq. mopt) and uncertainty [P] (twin gap)."""

    score: np.ndarray
    uncertainty: np.ndarray


def node_averaged_q(
    generalist: GeneralistNets, morphology: Morphology, features: Tensor, start_global: Tensor, start_nodes: Tensor
) -> Tensor:
    """The integrand of Eq. mopt for P designs x S start states: 1/N Σ_i Q_i(s0, π_mean(s0, ξ, G), ξ, G).

    features [P, N, d] (normalised design features), start_global [S, 5], start_nodes [S, N, 2]
    -> [K, P, S], one value per twin head, design and start state.
    """
    batch = GraphBatch.from_design_grid(morphology.graph, features, start_global, start_nodes)
    mean, _ = generalist.policy(batch)
    q = batch.node_mean(generalist.critic(batch, torch.tanh(mean)))  # [K, P * S]
    return q.reshape(q.shape[0], features.shape[0], start_global.shape[0])


def mopt(pair_q: Tensor, twin: str = "min") -> tuple[Tensor, Tensor]:
    """Eq. mopt: o(ξ, G) = E_{s0}[node-averaged Q], the expectation as the mean over states.

    pair_q [K, P, S] from node_averaged_q -> (o [P], with the twin heads combined per state by
    `twin`: "min" or "mean"; twin gap [P] = mean over states of max_k Q_k - min_k Q_k).
    """
    low = pair_q.min(dim=0).values
    combined = low if twin == "min" else pair_q.mean(dim=0)
    return combined.mean(dim=-1), (pair_q.max(dim=0).values - low).mean(dim=-1)


def conservative_score(objective: Tensor, twin_gap: Tensor, gap_penalty: float) -> Tensor:
    """The score the advisor ranks with: o(ξ, G) - gap_penalty * twin gap (not in the paper: a
    penalty on where the generalist's two critics disagree, as conservative objective models
    penalise leaving the data)."""
    return objective - gap_penalty * twin_gap


class Objective:
    """o(ξ, G) for one morphology, a generalist and a fixed set of start states."""

    def __init__(
        self,
        generalist: GeneralistNets,
        morphology: Morphology,
        start_global: Tensor,
        start_nodes: Tensor,
        chunk_transitions: int | None = None,
        precision: str = "float32",
        twin: str = DEFAULT_TWIN,
        gap_penalty: float = DEFAULT_GAP_PENALTY,
    ) -> None:
        self.device = start_global.device
        precision = search_precision(precision, self.device)
        if twin not in TWIN_REDUCTIONS:
            raise AdvisorError(f"twin must be one of {', '.join(TWIN_REDUCTIONS)}, not {twin!r}")
        if not gap_penalty >= 0:
            raise AdvisorError(f"the twin-gap penalty must be 0 or more, not {gap_penalty}")
        if start_global.shape[0] == 0:
            raise AdvisorError(f"{morphology.family}/{morphology.id} has no start states")
        if start_nodes.shape[1:] != (morphology.dof, 2):
            raise AdvisorError(
                f"start states of shape {tuple(start_nodes.shape)} do not fit {morphology.family}/{morphology.id} "
                f"({morphology.dof} nodes)"
            )
        self.generalist = generalist
        self.morphology = morphology
        self.space = morphology.design_space
        self.start_global = start_global.float()
        self.start_nodes = start_nodes.float()
        self.chunk_transitions = default_chunk(self.device) if chunk_transitions is None else chunk_transitions
        self.precision = precision
        self.twin = twin
        self.gap_penalty = gap_penalty

    def with_precision(self, precision: str) -> "Objective":
        """The same objective (generalist, graph, states) with the hidden products in `precision`."""
        return Objective(self.generalist, self.morphology, self.start_global, self.start_nodes,
                         self.chunk_transitions, precision, self.twin, self.gap_penalty)

    @property
    def num_start_states(self) -> int:
        return int(self.start_global.shape[0])

    def _chunks(self, num_designs: int) -> tuple[int, int]:
        """(designs, start states) per forward pass so that each holds about chunk_transitions transitions."""
        states = min(self.num_start_states, self.chunk_transitions)
        return max(1, min(num_designs, self.chunk_transitions // states)), states

    def _sums(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """Sums over states of the twin-combined Q and of the twin gap, chunk by chunk -> [P], [P]."""
        p = features.shape[0]
        p_step, s_step = self._chunks(p)
        score = features.new_zeros(p)
        spread = features.new_zeros(p)
        for p0 in range(0, p, p_step):
            for s0 in range(0, self.num_start_states, s_step):
                with matmul_precision(self.precision, self.device):
                    q = node_averaged_q(
                        self.generalist,
                        self.morphology,
                        features[p0 : p0 + p_step],
                        self.start_global[s0 : s0 + s_step],
                        self.start_nodes[s0 : s0 + s_step],
                    )
                s, u = mopt(q.float(), self.twin)
                n = q.shape[-1]
                score[p0 : p0 + p_step] += s * n
                spread[p0 : p0 + p_step] += u * n
        return score, spread

    def evaluate(self, designs: np.ndarray | Tensor) -> ObjectiveValues:
        """Score and uncertainty of designs [P, dim] (raw values within the bounds), without autograd."""
        designs = torch.as_tensor(np.asarray(designs, dtype=np.float64).reshape(-1, self.space.dim))
        with torch.inference_mode():
            score, spread = self._sums(design_features(self.space, designs.to(self.device)))
        n = self.num_start_states
        value, gap = score / n, spread / n
        return ObjectiveValues(conservative_score(value, gap, self.gap_penalty).double().cpu().numpy(),
                               gap.double().cpu().numpy())

    def __call__(self, designs: np.ndarray | Tensor) -> np.ndarray:
        """Scores [P] of designs [P, dim]."""
        return self.evaluate(designs).score

    def differentiable(self, designs: Tensor) -> Tensor:
        """Scores [P] of designs [P, dim] with autograd to the designs (for gradient ascent on ξ).

        The generalist's weights are not changed; gradients to them are the caller's to ignore.
        The scores are on the device of `designs`.
        """
        score, spread = self._sums(design_features(self.space, designs.to(self.device)))
        n = self.num_start_states
        return conservative_score(score / n, spread / n, self.gap_penalty).to(designs.device)
