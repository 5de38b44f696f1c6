"""The camera of pictures and films: side-on, with a long lens, through PyBullet's software
renderer (works headless).

The robots are planar (they move in the x-z plane), so a camera on the -y axis looking along
+y sees every limb at its true length. A long lens (a narrow field of view from far away)
keeps that view nearly orthographic: a limb at the back of the robot is drawn less than 1 %
smaller than one at the front. (PyBullet's TinyRenderer draws nothing with an orthographic
projection matrix, so a true orthographic camera is not available.) The camera is raised by
a few degrees so that the ground shows as a checkered strip against which motion can be seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sgmorph.sim.builder import ROOT_JOINTS
from sgmorph.sim.bullet import pybullet as p

WIDTH, HEIGHT = 640, 400
FIELD_OF_VIEW = 10.0
"""Vertical field of view (degrees) of the long lens."""
ELEVATION = 3.0
"""Degrees the camera looks down from the horizontal."""
TORSO_LINK = ROOT_JOINTS - 1
"""The link of the torso: it hangs from the last of the virtual root joints."""


@dataclass(frozen=True)
class Framing:
    """The part of the x-z plane a side-on picture shows: centred at (x, z), `half_height`
    metres above and below the centre (the width follows from the picture's aspect ratio)."""

    x: float
    z: float
    half_height: float


def robot_bounds(client: int, robot: int) -> tuple[np.ndarray, np.ndarray]:
    """The world axis-aligned bounding box (low, high) of every link of the robot."""
    lo, hi = p.getAABB(robot, -1, physicsClientId=client)
    lo, hi = np.asarray(lo), np.asarray(hi)
    for j in range(p.getNumJoints(robot, physicsClientId=client)):
        a, b = p.getAABB(robot, j, physicsClientId=client)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return lo, hi


def frame_robot(client: int, robot: int, aspect: float = WIDTH / HEIGHT, margin: float = 1.3) -> Framing:
    """A framing that shows the whole robot and the ground under it, with `margin` around it."""
    lo, hi = robot_bounds(client, robot)
    torso_x = float(p.getLinkState(robot, TORSO_LINK, physicsClientId=client)[4][0])
    top = float(max(hi[2], 0.3))
    half_width = max(torso_x - float(lo[0]), float(hi[0]) - torso_x, 0.3)
    half_height = max(top / 2, half_width / aspect) * margin
    return Framing(torso_x, top / 2, half_height)


def side_view(client: int, framing: Framing, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    """An RGB image (height, width, 3) of the world in `framing`, seen side-on with the long lens."""
    distance = framing.half_height / math.tan(math.radians(FIELD_OF_VIEW / 2))
    up = math.radians(ELEVATION)
    eye = (framing.x, -distance * math.cos(up), framing.z + distance * math.sin(up))
    view = p.computeViewMatrix(eye, (framing.x, 0.0, framing.z), (0, 0, 1))
    proj = p.computeProjectionMatrixFOV(fov=FIELD_OF_VIEW, aspect=width / height,
                                        nearVal=distance * 0.2, farVal=distance * 1.5)
    _, _, rgba, _, _ = p.getCameraImage(
        width, height, view, proj, renderer=p.ER_TINY_RENDERER, lightDirection=(1, -2, 3), physicsClientId=client
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]


def camera_image(client: int, robot: int, width: int = WIDTH, height: int = HEIGHT) -> np.ndarray:
    """An RGB image (height, width, 3) of the whole robot, side-on."""
    return side_view(client, frame_robot(client, robot, width / height), width, height)
