"""The locomotion task shared by all families: observation layout, reward, termination
(paper, "Experiments → Environments" and Appendix "Environment 1").

Pure numpy, so the simulator and the importers of lab recordings use the same definitions
without importing PyBullet.
"""

from __future__ import annotations

import numpy as np

CONTROL_DT = 0.0165
"""Seconds per env step (about 60 Hz), as PyBullet's locomotion tasks (pybullet_envs)."""
EPISODE_STEPS = 600
LINEAR_VELOCITY_SCALE = 0.3
ANGULAR_VELOCITY_SCALE = 0.1
JOINT_VELOCITY_SCALE = 0.1
FALL_REWARD = -1.0
"""Reward of the step on which the torso pitch leaves its allowed range (a termination)."""


def global_state(height: float, vx: float, pitch: float, pitch_rate: float, vz: float) -> np.ndarray:
    """The global state s^g given to every node: height relative to the start (m), scaled
    x-velocity, pitch (rad), scaled pitch rate, scaled z-velocity. Arguments may be arrays
    of equal shape; the result has a last axis of 5."""
    parts = (
        height,
        np.multiply(vx, LINEAR_VELOCITY_SCALE),
        pitch,
        np.multiply(pitch_rate, ANGULAR_VELOCITY_SCALE),
        np.multiply(vz, LINEAR_VELOCITY_SCALE),
    )
    if all(np.ndim(v) == 0 for v in parts):  # the simulator's hot path: one state
        return np.array(parts, dtype=np.float32)
    return np.stack(np.broadcast_arrays(*parts), axis=-1).astype(np.float32)


def node_states(joint_position: np.ndarray, joint_velocity: np.ndarray, motor_range: float) -> np.ndarray:
    """Node states s^i: joint position as a fraction of the motor range around the rest angle
    (in [-1, 1]) and scaled joint velocity; shape (..., N, 2)."""
    position = np.asarray(joint_position, dtype=np.float32)
    out = np.empty((*position.shape, 2), dtype=np.float32)
    out[..., 0] = position / motor_range
    out[..., 1] = np.asarray(joint_velocity) * JOINT_VELOCITY_SCALE
    return out


def locomotion_reward(x_velocity: float | np.ndarray) -> float | np.ndarray:
    """r(s) = max(Δx / 10, 0), with Δx the torso's velocity along x in m/s (paper, Environment 1)."""
    r = np.maximum(np.asarray(x_velocity, dtype=np.float64) / 10.0, 0.0)
    return float(r) if r.ndim == 0 else r


def has_fallen(pitch: float | np.ndarray, max_abs_pitch: float = 1.25) -> bool | np.ndarray:
    """The episode ends early when |torso pitch| exceeds max_abs_pitch radians."""
    fallen = np.abs(np.asarray(pitch)) > max_abs_pitch
    return bool(fallen) if fallen.ndim == 0 else fallen
