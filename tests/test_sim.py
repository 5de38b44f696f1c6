"""The PyBullet robots and the gymnasium env, on every built-in graph."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sgmorph.morphology import family_names, get_morphology, load_family
from sgmorph.sim import EPISODE_STEPS, MorphEnv
from sgmorph.sim.bullet import pybullet as p

GRAPHS = [(f, m.id) for f in family_names() for m in load_family(f).morphologies]


@pytest.mark.parametrize("family, morphology_id", GRAPHS)
def test_every_graph_runs_full_episodes(family: str, morphology_id: str) -> None:
    m = get_morphology(family, morphology_id)
    seed = sum(map(ord, morphology_id))
    for k, design in enumerate(m.design_space.sample(3, seed=seed)):
        env = MorphEnv(m, design)
        try:
            if k == 0:
                check_env(env, skip_render_check=True)
            obs, _ = env.reset(seed=seed + k)
            assert obs.shape == (5 + 2 * m.dof,) and obs.dtype == np.float32
            env.action_space.seed(k)
            steps, done = 0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
                assert np.all(np.isfinite(obs))
                assert reward == -1.0 if terminated else reward >= 0.0
                steps += 1
                done = terminated or truncated
            assert steps == EPISODE_STEPS or terminated
            assert not (terminated and truncated)
        finally:
            env.close()


def test_split_observation_and_design_features() -> None:
    m = get_morphology("crawler", "cr4b")
    env = MorphEnv(m, m.design_space.high)
    obs, _ = env.reset(seed=1)
    g, nodes = env.split_observation(obs)
    assert g.shape == (5,) and nodes.shape == (4, 2)
    np.testing.assert_array_equal(np.concatenate([g, nodes.ravel()]), obs)
    batch_g, batch_nodes = env.split_observation(np.stack([obs, obs]))
    assert batch_nodes.shape == (2, 4, 2)
    np.testing.assert_allclose(env.design_features, 1.0)
    env.close()


def test_seeded_reset_is_repeatable() -> None:
    m = get_morphology("halfcheetah", "hc4")
    env = MorphEnv(m, [0.3, 0.4, 0.5, 0.3])
    a = env.reset(seed=5)[0]
    env.step(np.ones(4, dtype=np.float32))
    b = env.reset(seed=5)[0]
    c = env.reset(seed=6)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    env.close()


def test_longer_limb_is_longer_in_the_simulation() -> None:
    m = get_morphology("halfcheetah", "hc3b")  # bthigh -> bshin, fthigh
    short, long = MorphEnv(m, [0.2, 0.3, 0.3]), MorphEnv(m, [0.6, 0.3, 0.3])
    for env in (short, long):
        env.reset(seed=0)
    # link_positions rows: torso, bthigh joint, bshin joint, fthigh joint
    thigh = [np.linalg.norm(e.link_positions()[2] - e.link_positions()[1]) for e in (short, long)]
    np.testing.assert_allclose(thigh, [0.2, 0.6], atol=1e-6)
    assert long.start_height > short.start_height + 0.3
    short.close(), long.close()


def test_design_changes_the_dynamics() -> None:
    m = get_morphology("halfcheetah", "hc4")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(120, 4)).astype(np.float32)
    xs = []
    for design in ([0.3, 0.3, 0.3, 0.3], [0.3, 0.3, 0.3, 0.5]):
        env = MorphEnv(m, design)
        env.reset(seed=0)
        xs.append([env.step(a)[4]["x"] for a in actions])
        env.close()
    # Same actions, same seed: the torso (not a design observation) moves differently.
    assert np.max(np.abs(np.array(xs[0]) - np.array(xs[1]))) > 0.05


def test_fall_is_a_termination_with_reward_minus_one() -> None:
    m = get_morphology("halfcheetah", "hc2")
    env = MorphEnv(m, [0.4, 0.4])
    env.reset(seed=0)
    p.resetJointState(env._robot, 2, 1.4, 0.0, physicsClientId=env._client)  # torso pitch joint
    _, reward, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
    assert (reward, terminated, truncated) == (-1.0, True, False)
    env.close()


def test_forward_motion_is_rewarded_as_velocity_over_ten() -> None:
    m = get_morphology("halfcheetah", "hc2")
    env = MorphEnv(m, [0.4, 0.4])
    env.reset(seed=0)
    p.resetJointState(env._robot, 0, 0.0, 2.0, physicsClientId=env._client)  # slide x at 2 m/s
    _, reward, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["x_velocity"] > 1.0
    assert reward == pytest.approx(info["x_velocity"] / 10)
    env.close()


def test_user_family_env_runs_like_a_builtin(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from sgmorph.morphology import load_family_file
    from tests.test_morphology import USER_FAMILY, write_family

    m = load_family_file(write_family(tmp_path, USER_FAMILY)).morphology("dog4")
    env = MorphEnv(m, m.design_space.sample(seed=0))
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    rewards = [env.step(env.action_space.sample())[1] for _ in range(100)]
    assert len(rewards) == 100 and env.num_nodes == 4
    env.close()
