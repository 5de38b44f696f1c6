"""n-step targets and the Monte-Carlo design head: the windows and returns match brute force,
the buckets carry them, and a generalist learns the returns they define."""

from __future__ import annotations

import random

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sgmorph.config import GraphSACConfig
from sgmorph.design.objective import Objective, scoring_nets
from sgmorph.errors import AdvisorError
from sgmorph.morphology import load_family
from sgmorph.nn.graph_batch import GraphBatch, design_features
from sgmorph.rl.graph_sac import Generalist
from sgmorph.rl.replay import GraphReplay, transitions_of
from sgmorph.rl.returns import episode_ends, n_step_window, returns_to_go
from sgmorph.rl.training import design_bucket
from sgmorph.store import Transitions

SMALL = dict(hidden_state=16, message_size=16, rounds=3, output_hidden=(64, 64), actor_lr=3e-3, critic_lr=3e-3)

episodes = st.lists(st.integers(1, 7), min_size=1, max_size=6)


def brute_episodes(lengths: list[int], rewards: list[float]) -> list[list[float]]:
    out, k = [], 0
    for n in lengths:
        out.append(rewards[k:k + n])
        k += n
    return out


@settings(max_examples=60, deadline=None)
@given(lengths=episodes, n=st.integers(1, 5), gamma=st.floats(0.0, 1.0), data=st.data())
def test_windows_and_returns_match_brute_force_within_episodes(lengths: list[int], n: int, gamma: float,
                                                               data: st.DataObject) -> None:
    m = sum(lengths)
    rewards = data.draw(st.lists(st.floats(-10, 10), min_size=m, max_size=m))
    ends_at = torch.zeros(m, dtype=torch.bool)
    ends_at[torch.tensor(lengths).cumsum(0) - 1] = True
    terminated = ends_at & torch.tensor(data.draw(st.lists(st.booleans(), min_size=m, max_size=m)))
    ends = episode_ends(terminated, ends_at & ~terminated)
    assert torch.equal(ends, ends_at)
    r = torch.tensor(rewards, dtype=torch.float64)
    total, last, steps = n_step_window(r, ends, gamma, n)
    g = returns_to_go(r, ends, gamma)
    row = 0
    for ep in brute_episodes(lengths, rewards):
        for t in range(len(ep)):
            k = min(n, len(ep) - t)
            assert steps[row] == k and last[row] == row + k - 1
            assert total[row] == pytest.approx(sum(gamma**j * ep[t + j] for j in range(k)), abs=1e-9)
            assert g[row] == pytest.approx(sum(gamma**j * ep[t + j] for j in range(len(ep) - t)), abs=1e-9)
            row += 1


def chain_transitions(morphology, episodes: int, length: int, seed: int) -> Transitions:
    """Episodes of `length` steps, each terminated at its end, whose states carry a level x
    (constant over the episode) and the steps left; the reward is x at every step, so the
    return-to-go is a function of the state."""
    g = torch.Generator().manual_seed(seed)
    m, n = episodes * length, morphology.dof
    step = torch.arange(m) % length
    level = torch.rand(episodes, generator=g).repeat_interleave(length) * 2 - 1
    obs_g = torch.zeros(m, 5)
    obs_g[:, 0], obs_g[:, 1] = level, (length - step).float() / length
    next_g = obs_g.clone()
    next_g[:, 1] -= 1.0 / length
    obs_n = torch.zeros(m, n, 2)
    design = torch.as_tensor(morphology.design_space.sample(seed=seed), dtype=torch.float32)
    return Transitions(
        obs_global=obs_g, obs_nodes=obs_n, action=torch.rand(m, n, generator=g) * 2 - 1, reward=level.clone(),
        next_obs_global=next_g, next_obs_nodes=obs_n.clone(), terminated=step == length - 1,
        truncated=torch.zeros(m, dtype=torch.bool), design=design.expand(m, -1).clone())


def chain_buckets(config: GraphSACConfig, length: int = 3) -> tuple[GraphReplay, list[torch.Tensor]]:
    """One bucket per crawler graph of chain_transitions, and each bucket's returns-to-go."""
    buckets, returns = [], []
    for k, morph in enumerate(load_family("crawler").morphologies):
        t = chain_transitions(morph, 130, length, seed=k)
        buckets.append(design_bucket(morph, t.design[0], t, config=config))
        returns.append(returns_to_go(t.reward, episode_ends(t.terminated, t.truncated), config.gamma))
    return GraphReplay(buckets), returns


def test_buckets_carry_n_step_windows_and_one_step_buckets_stay_as_they_were() -> None:
    morph = load_family("crawler").morphologies[0]
    t = chain_transitions(morph, 4, 5, seed=0)
    one = design_bucket(morph, t.design[0], t, config=GraphSACConfig())
    assert one.discount is None and one.return_to_go is None
    assert torch.equal(one.reward, t.reward) and torch.equal(one.next_obs_global, t.next_obs_global)
    three = design_bucket(morph, t.design[0], t, config=GraphSACConfig(n_step=3, gamma=0.9, mc_head=True))
    # row 3 of an episode of 5: its window holds steps 3 and 4 and ends the episode (terminated)
    assert float(three.reward[3]) == pytest.approx(float(t.reward[3] + 0.9 * t.reward[4]), rel=1e-6)
    assert torch.equal(three.next_obs_global[3], t.next_obs_global[4]) and three.terminated[3] == 1.0
    assert float(three.discount[3]) == pytest.approx(0.81) and float(three.discount[0]) == pytest.approx(0.729)
    assert torch.equal(three.next_obs_nodes[0], t.next_obs_nodes[2]) and three.terminated[0] == 0.0
    assert float(three.return_to_go[0]) == pytest.approx(sum(0.9**j * float(t.reward[j]) for j in range(5)), rel=1e-5)


def train(gen: Generalist, replay: GraphReplay, iterations: int) -> list[dict[str, float]]:
    rng, g = random.Random(0), torch.Generator().manual_seed(0)
    return [{k: float(v) for k, v in gen.update(replay.sample(32, 5, rng=rng, generator=g)).items()}
            for _ in range(iterations)]


def everything(replay: GraphReplay):
    return transitions_of(replay.buckets, [torch.arange(len(b)) for b in replay.buckets])


def fitted_q_error(n_step: int) -> float:
    """Mean |Q - return-to-go| after training on 3-step episodes with a target network that
    hardly moves (τ = 1e-4), so that only targets that need no bootstrap can be right."""
    torch.manual_seed(0)
    config = GraphSACConfig(**SMALL, n_step=n_step, gamma=0.9, tau=1e-4, alpha=0.0)
    replay, returns = chain_buckets(config)
    gen = Generalist(2, config)
    train(gen, replay, 150)
    t, g = everything(replay), torch.cat(returns)
    with torch.no_grad():
        return float((gen.q(t.batch, t.action, reduce="mean") - g).abs().mean())


@pytest.mark.usefixtures("one_torch_thread")
def test_n_step_critic_learns_returns_that_a_one_step_critic_must_bootstrap() -> None:
    """A 3-step window covers each 3-step episode to its end: the critic regresses on the whole
    return-to-go (|G| up to 2.7) and needs no target network; one-step targets do."""
    assert fitted_q_error(3) < 0.1
    assert fitted_q_error(1) > 0.3


@pytest.mark.usefixtures("one_torch_thread")
def test_design_head_learns_returns_to_go_and_scores_designs() -> None:
    torch.manual_seed(1)
    config = GraphSACConfig(**SMALL, mc_head=True, gamma=0.9)
    replay, returns = chain_buckets(config, length=4)
    gen = Generalist(2, config)
    head_losses = [s["design_head_loss"] for s in train(gen, replay, 200)]
    assert sum(head_losses[-20:]) < 0.2 * sum(head_losses[:20])
    t, g = everything(replay), torch.cat(returns)
    with torch.no_grad():
        predicted = t.batch.node_mean(gen.design_head(t.batch, t.action))[0]
    assert torch.corrcoef(torch.stack([predicted, g]))[0, 1] > 0.9
    # the weights travel with the generalist's tensors (its checkpoints)
    again = Generalist(2, config)
    again.load_tensors(gen.tensors())
    with torch.no_grad():
        assert torch.equal(again.design_head(t.batch, t.action), gen.design_head(t.batch, t.action))
    # the objective reads the head: one head, so no twin gap
    morph = load_family("crawler").morphologies[0]
    s0g, s0n = torch.randn(6, 5), torch.randn(6, morph.dof, 2)
    values = Objective(scoring_nets(gen, "mc"), morph, s0g, s0n).evaluate(morph.design_space.sample(seed=3)[None])
    assert values.uncertainty[0] == 0.0
    features = design_features(morph.design_space, torch.as_tensor(morph.design_space.sample(seed=3)[None]))
    batch = GraphBatch.from_design_grid(morph.graph, features, s0g, s0n)
    with torch.no_grad():
        expected = batch.node_mean(gen.design_head(batch, torch.tanh(gen.policy(batch)[0])))[0].mean()
    assert values.score[0] == pytest.approx(float(expected), rel=1e-5)


def test_scoring_with_the_design_head_needs_one() -> None:
    with pytest.raises(AdvisorError, match="no design head"):
        scoring_nets(Generalist(2, GraphSACConfig(**SMALL)), "mc")
