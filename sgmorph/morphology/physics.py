"""The simulator's own constants that change the physics, and the episode length (no numpy:
the CLI lists families and builds its options without importing it). sgmorph.morphology.task
re-exports them."""

from __future__ import annotations

CONTROL_DT = 0.0165
"""Seconds per env step (about 60 Hz), as PyBullet's locomotion tasks (pybullet_envs)."""
FRAME_SKIP = 4
"""Physics steps per env step: the physics time step is CONTROL_DT / FRAME_SKIP."""
GRAVITY = -9.81
"""Gravity along z (m/s²)."""
GROUND_FRICTION = 0.9
"""Sliding friction of the ground and of every terrain block (PyBullet multiplies it with a limb's)."""
EPISODE_STEPS = 600
"""Steps of an episode before it is truncated (the default max_steps of the env and of collect)."""


def simulator_constants() -> dict[str, float]:
    """The simulator's own constants that change the physics, as they enter a body's identity
    (Morphology.identity): the physics time step, the frame skip, gravity, ground friction."""
    return {"simulator.time_step": CONTROL_DT / FRAME_SKIP, "simulator.frame_skip": float(FRAME_SKIP),
            "simulator.gravity": GRAVITY, "simulator.ground_friction": GROUND_FRICTION}
