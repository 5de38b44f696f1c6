"""PyBullet robots built from (G, ξ), the locomotion gymnasium env, terrain and rendering."""

from sgmorph.sim.env import EPISODE_STEPS, MorphEnv, make_env
from sgmorph.morphology.task import locomotion_reward

__all__ = ["EPISODE_STEPS", "MorphEnv", "locomotion_reward", "make_env"]
