"""Does bfloat16 change what the specialist learns? MLP SAC trained online on HalfCheetah hc2
(one fixed design) in float32 and in bfloat16, same seeds: episodic returns side by side.

    python -m bench.precision_returns [--episodes 20] [--steps 300] [--train-iters 300] [--seeds 0,1]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from sgmorph.collect import run_episode
from sgmorph.config import SACConfig
from sgmorph.morphology import get_morphology
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import SpecialistPolicy
from sgmorph.sim import MorphEnv


def returns(precision: str, seed: int, episodes: int, steps: int, train_iters: int) -> list[float]:
    """Episodic returns of a specialist trained after every episode (as `collect --policy sac`)."""
    morphology = get_morphology("halfcheetah", "hc2")
    torch.manual_seed(seed)
    specialist = Specialist(5 + 2 * morphology.dof, morphology.dof, SACConfig(precision=precision))
    policy = SpecialistPolicy(specialist, train_iters, seed)
    env = MorphEnv(morphology, morphology.design_space.sample(seed=0), max_steps=steps)
    try:
        out = []
        for k in range(episodes):
            episode = run_episode(env, policy, seed * 1000 + k)
            policy.observe(episode)
            out.append(float(np.sum(episode.reward)))
        return out
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--train-iters", type=int, default=300)
    parser.add_argument("--seeds", default="0,1")
    args = parser.parse_args()
    torch.set_num_threads(1)
    result = {}
    for seed in (int(s) for s in args.seeds.split(",")):
        for precision in ("float32", "bfloat16"):
            r = returns(precision, seed, args.episodes, args.steps, args.train_iters)
            result[f"{precision} seed {seed}"] = {"first_3": [round(x, 2) for x in r[:3]],
                                                 "last_5_mean": round(float(np.mean(r[-5:])), 2)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
