"""Env steps per second vs raw stepSimulation on the same robot.

    python -m bench.env_steps [--family halfcheetah --morphology hc6 --steps 3000 --repeats 5]

The raw reference replays, from the same reset state, the exact joint torques the env
applied (recorded in an untimed pass), calling stepSimulation SUBSTEPS times per control
step with no observation, reward or checks: both runs simulate the same trajectory, so
the ratio measures the env's own overhead. The env must reach >= 80 % of the raw rate.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sgmorph.morphology import get_morphology
from sgmorph.sim import MorphEnv
from sgmorph.sim.bullet import pybullet as p
from sgmorph.sim.env import SUBSTEPS, joint_spring_torque


def record_torques(env: MorphEnv, actions: np.ndarray) -> np.ndarray:
    """The joint torques the env applies for these actions from reset(seed=0) (untimed)."""
    env.reset(seed=0)
    torques = []
    for a in actions:
        states = p.getJointStates(env._robot, env._node_joints, physicsClientId=env._client)
        q, qd = np.array([s[0] for s in states]), np.array([s[1] for s in states])
        torques.append(env.morphology.motor["max_torque"] * a + joint_spring_torque(q, qd, env.morphology.motor["stiffness"]))
        env.step(a)
    return np.array(torques)


def time_env(env: MorphEnv, actions: np.ndarray) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return len(actions) / (time.perf_counter() - start)


def time_raw(env: MorphEnv, torques: np.ndarray) -> float:
    env.reset(seed=0)
    client, robot, joints = env._client, env._robot, env._node_joints
    start = time.perf_counter()
    for tau in torques:
        p.setJointMotorControlArray(robot, joints, p.TORQUE_CONTROL, forces=tau, physicsClientId=client)
        for _ in range(SUBSTEPS):
            p.stepSimulation(physicsClientId=client)
    return len(torques) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", default="halfcheetah")
    parser.add_argument("--morphology", default="hc6")
    parser.add_argument("--steps", type=int, default=600, help="one episode without early termination")
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    m = get_morphology(args.family, args.morphology)
    env = MorphEnv(m, m.design_space.sample(seed=0))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(args.steps, m.dof)).astype(np.float32)
    env.max_steps = args.steps
    torques = record_torques(env, actions)
    env_rates, raw_rates, ratios = [], [], []
    for _ in range(args.repeats):
        raw = time_raw(env, torques)
        ours = time_env(env, actions)
        raw_rates.append(raw)
        env_rates.append(ours)
        ratios.append(ours / raw)
    env.close()
    print(f"{args.family}/{args.morphology}: {args.steps} steps x {args.repeats} runs")
    print(f"raw stepSimulation x{SUBSTEPS}: median {statistics.median(raw_rates):,.0f} control steps/s")
    print(f"MorphEnv.step:          median {statistics.median(env_rates):,.0f} steps/s")
    print(f"ratio env/raw: median {statistics.median(ratios):.1%} (min {min(ratios):.1%}, max {max(ratios):.1%}); target >= 80%")


if __name__ == "__main__":
    main()
