"""The locomotion task shared by all built-in families (paper, "Experiments → Environments")."""

from __future__ import annotations

FALL_REWARD = -1.0
"""Reward of the step on which the torso pitch leaves its allowed range (a termination)."""


def locomotion_reward(x_velocity: float) -> float:
    """r(s) = max(Δx / 10, 0), with Δx the torso's velocity along x in m/s (paper, Environment 1)."""
    return max(x_velocity / 10.0, 0.0)


def has_fallen(pitch: float, max_abs_pitch: float = 1.25) -> bool:
    """The episode ends early when |torso pitch| exceeds max_abs_pitch radians."""
    return abs(pitch) > max_abs_pitch
