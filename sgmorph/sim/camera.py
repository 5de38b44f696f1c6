"""The camera of the env's rgb_array render: PyBullet's software renderer (works headless)."""

from __future__ import annotations

import numpy as np

from sgmorph.sim.bullet import pybullet as p

WIDTH, HEIGHT = 640, 400


def camera_image(client: int, robot: int, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    """An RGB image (height, width, 3) of the robot seen from its side."""
    torso = p.getLinkState(robot, 2, physicsClientId=client)[4]
    lo, hi = p.getAABB(robot, -1, physicsClientId=client)
    for j in range(p.getNumJoints(robot, physicsClientId=client)):
        a, b = p.getAABB(robot, j, physicsClientId=client)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    extent = float(max(hi[0] - lo[0], hi[2] - 0.0, 0.8))
    target = (float(torso[0]), 0.0, float(max(hi[2], 0.3)) / 2)
    view = p.computeViewMatrixFromYawPitchRoll(target, extent * 1.7, yaw=0, pitch=-12, roll=0, upAxisIndex=2)
    proj = p.computeProjectionMatrixFOV(fov=50, aspect=width / height, nearVal=0.05, farVal=50)
    _, _, rgba, _, _ = p.getCameraImage(
        width, height, view, proj, renderer=p.ER_TINY_RENDERER, lightDirection=(1, -2, 3), physicsClientId=client
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]
