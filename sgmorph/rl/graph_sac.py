"""Graph-SAC, the generalist (paper, "Graph Soft Actor Critic"; Appendix table (b)).

The losses are those of SAC, taken at node level: every node's Q regresses to a target
made of the *node-averaged* target Q and that node's own log-probability (Eq. GNN::value),
and the policy maximises the node-averaged Q minus the node-averaged α log π
(Eq. GNN::policy). Each batch mixes graphs (128 transitions from each of 5 (G, ξ) pairs)
and is one GraphBatch, so one forward pass handles all of them.

API for the design advisor (Eq. mopt)::

    gen, meta = load_generalist(folder)               # sgmorph.rl.models; or a freshly trained one
    feats = design_features(morphology.design_space, designs)          # [P, N, d]
    batch = GraphBatch.from_design_grid(morphology.graph, feats, s0_global, s0_nodes)
    mean, log_std = gen.policy(batch)                 # per node, P*K transitions
    q = gen.q(batch, torch.tanh(mean))                # [P*K], node-averaged, min of twins
    # sgmorph.design.objective.Objective evaluates this for many designs in chunks (Eq. mopt)
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from sgmorph.config import GraphSACConfig
from sgmorph.morphology import BODY_FEATURES, EDGE_FEATURES
from sgmorph.morphology.task import GLOBAL_DIM, NODE_DIM
from sgmorph.nn.device import CPU
from sgmorph.nn.gnn import SEPARATE_TWINS, GNNShape, GraphPolicy, GraphQ, separate_twin_names
from sgmorph.nn.graph_batch import GraphBatch
from sgmorph.nn.heads import sample_tanh_gaussian
from sgmorph.nn.precision import matmul_precision
from sgmorph.rl.replay import GraphTransitions
from sgmorph.rl.core import ActorCritic
from sgmorph.rl.updates import frozen, soft_update


def input_layout(params_per_node: int) -> dict[str, list[str]]:
    """What the generalist's networks read, by name, in order: recorded in its checkpoints so
    that one trained on other inputs is refused rather than misread (sgmorph.rl.models)."""
    return {
        "node": ["s^g"] * GLOBAL_DIM + ["s^i"] * NODE_DIM + [f"xi^i[{k}]" for k in range(params_per_node)],
        "body": list(BODY_FEATURES),
        "edge": list(EDGE_FEATURES),
    }


def graph_q_target(
    batch: GraphBatch,
    reward: Tensor,
    terminated: Tensor,
    next_q: Tensor,
    next_log_prob: Tensor,
    gamma: float | Tensor,
    alpha: float,
) -> Tensor:
    """Per-node soft target of Eq. GNN::value:
    y_i = r + γ (1 - done) (1/N Σ_j Q̂_j(s', a') - α log π_i(a'_i | s')).

    next_q [transitions] is the node-averaged target Q (min over the twins), next_log_prob [nodes].
    With n-step targets (not in the paper) r sums k rewards, s' is the state k steps on and
    `gamma` is γ^k per transition [transitions] (sgmorph.rl.returns.n_step_window).
    """
    owner = batch.structure.graph_of_node
    discount = gamma[owner] if isinstance(gamma, Tensor) else gamma
    return reward[owner] + discount * (1.0 - terminated[owner]) * (next_q[owner] - alpha * next_log_prob)


def graph_q_loss(batch: GraphBatch, q_nodes: Tensor, target_nodes: Tensor) -> Tensor:
    """Eq. GNN::value: E_(G,ξ) E_transitions [1/N Σ_i ||Q_i(s, a) - y_i||²], summed over twins [K, nodes]."""
    per_transition = batch.node_mean((q_nodes - target_nodes).square())  # [K, transitions]
    return per_transition.mean(dim=-1).sum()


def graph_policy_loss(batch: GraphBatch, q_of_policy_action: Tensor, log_prob_nodes: Tensor, alpha: float) -> Tensor:
    """Eq. GNN::policy: E [ -1/N Σ_i Q_i(s, π(s)) + α 1/N Σ_i log π_i(a_i | s) ], a ~ π reparameterised.

    q_of_policy_action [transitions] is already node-averaged (min over the twins). The paper
    prints the entropy term with a minus sign; as in SAC (Eq. SAC::policy) it is +α log π.
    """
    return (alpha * batch.node_mean(log_prob_nodes) - q_of_policy_action).mean()


def design_head_loss(batch: GraphBatch, value_nodes: Tensor, return_to_go: Tensor) -> Tensor:
    """The design head's regression (not in the paper): E [1/N Σ_i ||M_i(s, a) - G||²], every
    node's output regressed on its transition's Monte-Carlo return-to-go G [transitions]
    (sgmorph.rl.returns.returns_to_go), as the critic's nodes regress on y in Eq. GNN::value."""
    owner = batch.structure.graph_of_node
    return batch.node_mean((value_nodes - return_to_go[owner]).square()).mean()


class Generalist(ActorCritic):
    """Graph-SAC actor and twin critic shared by every morphology of one family.

    Node input x^i = s^g (5) ++ s^i (2) ++ ξ^i (params_per_node) (++ a^i for Q), with the
    body layout f^i and the edge features of the graph (sgmorph.nn.gnn). The networks live on
    `device`; batches must be there too.
    """

    def __init__(self, params_per_node: int, config: GraphSACConfig | None = None, device: torch.device = CPU) -> None:
        self.config = c = config or GraphSACConfig()
        self.params_per_node = params_per_node
        in_features = GLOBAL_DIM + NODE_DIM + params_per_node
        shape = GNNShape(c.hidden_state, c.message_size, c.rounds, tuple(c.output_hidden))
        super().__init__(GraphPolicy(in_features, shape, log_std_bounds=(c.log_std_min, c.log_std_max)),
                         lambda: GraphQ(in_features, shape), c, device)
        self.design_head: GraphQ | None = None
        if c.mc_head:  # a one-headed critic on returns-to-go, in the same Adam (its state after the critic's)
            self.design_head = GraphQ(in_features, shape, k=1).to(device)
            self.optimizer.add_param_group({"params": list(self.design_head.parameters()), "lr": c.critic_lr})

    def policy(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        """(mean, log_std) [nodes] of each node's pre-tanh Gaussian; the mean action is tanh(mean)."""
        return self.actor(batch)

    def q(self, batch: GraphBatch, action: Tensor, reduce: str = "min", target: bool = False) -> Tensor:
        """Node-averaged Q [transitions] of per-node actions [nodes]: min (or mean) over the twins."""
        net = self.critic_target if target else self.critic
        q = batch.node_mean(net(batch, action))
        return q.min(dim=0).values if reduce == "min" else q.mean(dim=0)

    @torch.no_grad()
    def act(self, batch: GraphBatch, deterministic: bool = False) -> Tensor:
        """Per-node actions [nodes] in [-1, 1]."""
        return sample_tanh_gaussian(*self.policy(batch), deterministic=deterministic)[0]

    def update(self, t: GraphTransitions) -> dict[str, Tensor]:
        """One Graph-SAC update (Eqs. GNN::value and GNN::policy) of actor, twin critic and targets;
        the losses as 0-d tensors on the device (sgmorph.rl.updates.to_floats reads them)."""
        c = self.config
        batch = t.batch
        with matmul_precision(c.precision, self.device):
            with torch.no_grad():
                next_batch = t.next_batch
                next_action, next_log_prob = sample_tanh_gaussian(*self.policy(next_batch))
                next_q = self.q(next_batch, next_action, target=True)
                discount = c.gamma if t.discount is None else t.discount
                target = graph_q_target(batch, t.reward, t.terminated, next_q, next_log_prob, discount, c.alpha)
            q_loss = graph_q_loss(batch, self.critic(batch, t.action), target)
            action, log_prob = sample_tanh_gaussian(*self.policy(batch))
            with frozen(self.critic):
                q_pi = self.q(batch, action)
            policy_loss = graph_policy_loss(batch, q_pi, log_prob, c.alpha)
            loss, stats = q_loss + policy_loss, {}
            if self.design_head is not None and t.return_to_go is not None:
                head_loss = design_head_loss(batch, self.design_head(batch, t.action)[0], t.return_to_go)
                loss, stats = loss + head_loss, {"design_head_loss": head_loss.detach()}
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        soft_update(self.critic_target, self.critic, c.tau)
        return {"q_loss": q_loss.detach(), "policy_loss": policy_loss.detach(), "q": q_pi.mean().detach(), **stats}

    def _modules(self) -> dict[str, torch.nn.Module]:
        modules = super()._modules()
        return modules if self.design_head is None else {**modules, "design_head": self.design_head}

    def describe(self) -> dict[str, Any]:
        """Shapes needed to rebuild the networks from a checkpoint."""
        return {"params_per_node": self.params_per_node, "input_layout": input_layout(self.params_per_node)}

    def load_tensors(self, tensors: dict[str, Tensor]) -> None:
        """Inverse of tensors(); also reads checkpoints whose twin critics were separate networks."""
        actor_params = len(list(self.actor.parameters()))
        super().load_tensors(stack_twin_optimizer_state(tensors, actor_params, self.critic))


def stack_twin_optimizer_state(tensors: dict[str, Tensor], actor_params: int, critic: GraphQ) -> dict[str, Tensor]:
    """Checkpoint tensors whose Adam state follows the parameters of K separate twin critics
    (each twin's weights their own parameters) renumbered and stacked for the stacked critic;
    other checkpoints as they are. (The weights themselves are stacked by GraphQ's loader.)"""
    if not any(key.startswith("critic.gnns.") for key in tensors):
        return tensors
    old_index = {name: actor_params + i for i, name in enumerate(separate_twin_names(critic))}
    out = {k: v for k, v in tensors.items() if not k.startswith("optim.") or int(k.split(".")[1]) < actor_params}
    for j, (name, _) in enumerate(critic.named_parameters()):
        new, old = next((new, old) for new, old in SEPARATE_TWINS.items() if name.startswith(new))
        members = [old_index[f"{old}{k}.{name[len(new):]}"] for k in range(critic.k)]
        first = f"optim.{members[0]}."
        for state in [key[len(first):] for key in tensors if key.startswith(first)]:
            values = [tensors[f"optim.{i}.{state}"] for i in members]
            out[f"optim.{actor_params + j}.{state}"] = values[0] if values[0].dim() == 0 else torch.stack(values)
    return out
