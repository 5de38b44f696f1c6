"""The locomotion task shared by all families: observation layout, reward, termination
(paper, "Experiments → Environments" and Appendix "Environment 1").

Pure numpy, so the simulator and the importers of lab recordings use the same definitions
without importing PyBullet.
"""

from __future__ import annotations

import numpy as np

from sgmorph.morphology.physics import (CONTROL_DT, EPISODE_STEPS, FRAME_SKIP, GRAVITY, GROUND_FRICTION,
                                       simulator_constants)

GLOBAL_DIM = 5
"""Length of the global state s^g (global_state), given to every node."""
NODE_DIM = 2
"""Length of a node's state s^i (node_states): joint position and velocity."""
LINEAR_VELOCITY_SCALE = 0.3
ANGULAR_VELOCITY_SCALE = 0.1
JOINT_VELOCITY_SCALE = 0.1
GLOBAL_SCALE = np.array([1.0, LINEAR_VELOCITY_SCALE, 1.0, ANGULAR_VELOCITY_SCALE, LINEAR_VELOCITY_SCALE])
"""Scales of (height, x-velocity, pitch, pitch rate, z-velocity) in the global state."""
FALL_REWARD = -1.0
"""Reward of the step on which the torso pitch leaves its allowed range (a termination)."""


def observation_size(num_nodes: int) -> int:
    """Length of the flat observation [s^g, s^0, ..., s^{N-1}] of a robot of `num_nodes` nodes."""
    return GLOBAL_DIM + NODE_DIM * num_nodes


def global_state(height: float, vx: float, pitch: float, pitch_rate: float, vz: float) -> np.ndarray:
    """The global state s^g given to every node: height relative to the start (m), scaled
    x-velocity, pitch (rad), scaled pitch rate, scaled z-velocity. Arguments may be arrays
    of one shape (or scalars); the result has a last axis of 5."""
    parts = (height, vx, pitch, pitch_rate, vz)
    try:
        raw = np.array(parts, dtype=np.float64)
    except ValueError:  # scalars mixed with arrays
        raw = np.array(np.broadcast_arrays(*parts), dtype=np.float64)
    if raw.ndim > 1:
        raw = np.moveaxis(raw, 0, -1)
    return (raw * GLOBAL_SCALE).astype(np.float32)


def node_states(joint_position: np.ndarray, joint_velocity: np.ndarray, motor_range: float) -> np.ndarray:
    """Node states s^i: joint position as a fraction of the motor range around the rest angle
    (in [-1, 1]) and scaled joint velocity; shape (..., N, 2)."""
    position = np.asarray(joint_position, dtype=np.float32)
    out = np.empty((*position.shape, NODE_DIM), dtype=np.float32)
    out[..., 0] = position / motor_range
    out[..., 1] = np.asarray(joint_velocity) * JOINT_VELOCITY_SCALE
    return out


def locomotion_reward(x_velocity: float | np.ndarray) -> float | np.ndarray:
    """r(s) = max(Δx / 10, 0), with Δx the torso's velocity along x in m/s (paper, Environment 1)."""
    if np.ndim(x_velocity) == 0:  # the simulator's hot path: one step
        return max(float(x_velocity) / 10.0, 0.0)
    return np.maximum(np.asarray(x_velocity, dtype=np.float64) / 10.0, 0.0)


def has_fallen(pitch: float | np.ndarray, max_abs_pitch: float = 1.25) -> bool | np.ndarray:
    """The episode ends early when |torso pitch| exceeds max_abs_pitch radians."""
    if np.ndim(pitch) == 0:
        return abs(float(pitch)) > max_abs_pitch
    return np.abs(np.asarray(pitch)) > max_abs_pitch
