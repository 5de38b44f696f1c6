"""Build a PyBullet multibody from (G, ξ): one builder for every tree graph of every family.

The robots are planar (sagittal plane), like PyBullet's HalfCheetah: the fixed base carries
three virtual joints (slide x, slide z, hinge pitch) that move the torso, and each graph
node is a hinge about y with a capsule limb hanging from it (docs/decisions.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sgmorph.sim.bullet import pybullet as p

from sgmorph.morphology import TORSO, Morphology
from sgmorph.morphology.task import GROUND_FRICTION

ROOT_JOINTS = 3
"""Virtual joints before the first node joint: slide x, slide z, hinge pitch (the torso)."""

TORSO_COLOUR = (0.35, 0.35, 0.4, 1.0)
LIMB_COLOURS = ((0.85, 0.35, 0.2, 1.0), (0.2, 0.5, 0.85, 1.0), (0.3, 0.7, 0.3, 1.0), (0.8, 0.7, 0.2, 1.0))
VIRTUAL_MASS = 1e-3


@dataclass(frozen=True)
class Limb:
    """Geometry of one node's limb for a given design."""

    length: float
    rest_angle: float


def limbs_for_design(morphology: Morphology, design: np.ndarray) -> list[Limb]:
    """Read each node's limb length and rest angle from the design vector.

    The design parameter `length` sets the limb length; `orientation` is added to the
    node's rest angle (radians about y, positive tilts the limb backwards).
    """
    space = morphology.design_space
    values = np.asarray(design, dtype=np.float64).reshape(morphology.dof, space.params_per_node)
    names = [prm.name for prm in space.params]
    limbs = []
    for node, row in zip(morphology.node_specs, values):
        given = dict(zip(names, row))
        limbs.append(Limb(length=float(given.get("length", 0.4)), rest_angle=node.rest_angle + float(given.get("orientation", 0.0))))
    return limbs


def _quat_y(angle: float) -> tuple[float, float, float, float]:
    return (0.0, float(np.sin(angle / 2)), 0.0, float(np.cos(angle / 2)))


def build_robot(client: int, morphology: Morphology, design: np.ndarray, visual: bool = False) -> int:
    """Create the robot in the given physics client and return its body id.

    Joint order: 0 slide x, 1 slide z, 2 torso pitch, then one hinge per graph node in the
    graph's node order, so node i is joint ROOT_JOINTS + i.
    """
    torso, limb_cfg, motor = morphology.torso, morphology.limb, morphology.motor
    limbs = limbs_for_design(morphology, design)
    half = torso["length"] / 2
    to_x = _quat_y(np.pi / 2)

    def shape(kind: str, **kw: object) -> int:
        maker = p.createVisualShape if kind == "visual" else p.createCollisionShape
        return maker(p.GEOM_CAPSULE, physicsClientId=client, **kw)

    torso_col = shape("col", radius=torso["radius"], height=torso["length"], collisionFrameOrientation=to_x)
    torso_vis = shape("visual", radius=torso["radius"], length=torso["length"], visualFrameOrientation=to_x, rgbaColor=TORSO_COLOUR) if visual else -1

    masses = [VIRTUAL_MASS, VIRTUAL_MASS, torso["mass"]]
    cols = [-1, -1, torso_col]
    viss = [-1, -1, torso_vis]
    positions: list[tuple[float, float, float]] = [(0, 0, 0)] * 3
    orientations = [(0.0, 0.0, 0.0, 1.0)] * 3
    inertial = [(0.0, 0.0, 0.0)] * 3
    parents = [0, 1, 2]
    types = [p.JOINT_PRISMATIC, p.JOINT_PRISMATIC, p.JOINT_REVOLUTE]
    axes = [(1, 0, 0), (0, 0, 1), (0, 1, 0)]

    for i, (node, limb) in enumerate(zip(morphology.node_specs, limbs)):
        parent = morphology.graph.parents[i]
        if parent == TORSO:
            positions.append((node.mount * half, node.lateral, 0.0))
            parents.append(ROOT_JOINTS)  # link index 2 (torso) is parent index 3
        else:
            positions.append((0.0, 0.0, -limbs[parent].length))
            parents.append(ROOT_JOINTS + parent + 1)
        orientations.append(_quat_y(limb.rest_angle))
        masses.append(limb_cfg["density"] * limb.length)
        offset = (0.0, 0.0, -limb.length / 2)
        cols.append(shape("col", radius=limb_cfg["radius"], height=limb.length, collisionFramePosition=offset))
        colour = LIMB_COLOURS[morphology.graph.depth(i) % len(LIMB_COLOURS)]
        viss.append(shape("visual", radius=limb_cfg["radius"], length=limb.length, visualFramePosition=offset, rgbaColor=colour) if visual else -1)
        inertial.append(offset)
        types.append(p.JOINT_REVOLUTE)
        axes.append((0, 1, 0))

    n_links = len(masses)
    body = p.createMultiBody(
        baseMass=0,
        baseCollisionShapeIndex=-1,
        baseVisualShapeIndex=-1,
        basePosition=(0, 0, 0),
        linkMasses=masses,
        linkCollisionShapeIndices=cols,
        linkVisualShapeIndices=viss,
        linkPositions=positions,
        linkOrientations=orientations,
        linkInertialFramePositions=inertial,
        linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)] * n_links,
        linkParentIndices=parents,
        linkJointTypes=types,
        linkJointAxis=axes,
        physicsClientId=client,
    )
    for j in range(n_links):
        is_node = j >= ROOT_JOINTS
        p.changeDynamics(
            body,
            j,
            lateralFriction=limb_cfg["friction"],
            linearDamping=0.0,
            angularDamping=0.0,
            jointDamping=motor["damping"] if is_node else 0.0,
            physicsClientId=client,
        )
        if is_node:
            # Rotor inertia (armature) on the limb, as in MuJoCo's HalfCheetah: without it a
            # 0.2 m limb under 30-65 Nm accelerates past any 60 Hz controller.
            inertia = np.array(p.getDynamicsInfo(body, j, physicsClientId=client)[2]) + motor.get("armature", 0.1)
            p.changeDynamics(
                body,
                j,
                jointLowerLimit=-motor["range"],
                jointUpperLimit=motor["range"],
                localInertiaDiagonal=inertia.tolist(),
                physicsClientId=client,
            )
    # Joints start with velocity motors that hold them; release them so torques act alone.
    p.setJointMotorControlArray(body, list(range(n_links)), p.VELOCITY_CONTROL, forces=[0.0] * n_links, physicsClientId=client)
    return body


def build_terrain(client: int, morphology: Morphology, visual: bool = False) -> list[int]:
    """The ground plane, plus blocks for a stairs terrain. Returns the body ids."""
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    bodies = [p.createMultiBody(0, plane, -1, physicsClientId=client)]
    terrain = morphology.terrain
    if terrain.get("type") == "stairs":
        length, height = terrain.get("step_length", 0.8), terrain.get("step_height", 0.04)
        start = terrain.get("start", 1.0)
        for k in range(int(terrain.get("steps", 12))):
            top = height * (k + 1)
            half = (length / 2, 2.0, top / 2)
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(0.6, 0.55, 0.5, 1), physicsClientId=client) if visual else -1
            bodies.append(p.createMultiBody(0, col, vis, basePosition=(start + length * (k + 0.5), 0, top / 2), physicsClientId=client))
    for b in bodies:
        p.changeDynamics(b, -1, lateralFriction=GROUND_FRICTION, physicsClientId=client)
    return bodies
