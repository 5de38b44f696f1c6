"""Make the sample recordings in datasets/: a short simulated HalfCheetah hc3b run written in
every supported format (`python -m sgmorph.samples [FOLDER]`)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from sgmorph.collect import RandomPolicy, run_episode
from sgmorph.ingest import export
from sgmorph.morphology import Morphology, get_morphology
from sgmorph.sim import MorphEnv
from sgmorph.store import Episode

FAMILY, MORPHOLOGY, DESIGN = "halfcheetah", "hc3b", (0.45, 0.35, 0.4)
"""The robot of the samples (the mappings in datasets/ name it too)."""


def simulate(morphology: Morphology, design: np.ndarray | tuple[float, ...], episodes: int, steps: int,
             seed: int = 0) -> list[Episode]:
    """`episodes` random-policy episodes of at most `steps` steps."""
    env = MorphEnv(morphology, design, max_steps=steps)
    try:
        policy = RandomPolicy(morphology.dof, seed)
        return [run_episode(env, policy, seed + k) for k in range(episodes)]
    finally:
        env.close()


def make_samples(folder: str | Path, episodes: int = 2, steps: int = 80) -> list[Path]:
    """Write the sample recordings (replacing old ones); return their paths."""
    folder = Path(folder)
    morphology = get_morphology(FAMILY, MORPHOLOGY)
    eps = simulate(morphology, DESIGN, episodes, steps)
    rate = 1.0 / export.CONTROL_DT
    out = []
    for storage in ("sqlite3", "mcap"):
        bag = folder / f"hc3b-run.{'db3' if storage == 'sqlite3' else 'mcap'}-bag"
        shutil.rmtree(bag, ignore_errors=True)
        out.append(export.write_rosbag(bag, morphology, eps, storage=storage, joint_hz=4 * rate, imu_hz=3 * rate))
    out.append(export.write_csv(folder / "hc3b-run.csv", morphology, eps))
    out.append(export.write_parquet(folder / "hc3b-run.parquet", morphology, eps))
    out.append(export.write_d4rl(folder / "hc3b-run.d4rl.h5", eps))
    out.append(export.write_minari(folder / "hc3b-run.minari.h5", eps))
    return out


if __name__ == "__main__":
    for path in make_samples(sys.argv[1] if len(sys.argv) > 1 else "datasets"):
        print(path)
