"""A robot (G, ξ) as a URDF or MJCF file to build or simulate it elsewhere (`sgmorph export`).

Both files are written from one description, `describe_robot`, which builds the robot in the
environment's own PyBullet world (MorphEnv) and reads it back: link masses, inertias (with the
rotor inertia the builder adds), inertial, joint and shape frames, joint axes, capsules,
friction, colours, the terrain, gravity and the time step. What PyBullet keeps but cannot report
(joint limits, damping) and what the env applies as torque (motor limit, joint spring) come from
`Morphology.joints()`, the same per-node settings the simulator uses. No geometry is written down
twice: a change to the builder changes the exports.

The robots are planar. As in the simulator, the first three joints are virtual: slide x
(`rootx`), slide z (`rootz`) and the torso's pitch (`rooty`), carried by two links of
VIRTUAL_MASS; then one hinge per graph node, named after the node, in the graph's order.
A robot built for real drops the three and takes the torso as its base.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from sgmorph.errors import SgmorphError
from sgmorph.morphology import Morphology
from sgmorph.morphology.task import CONTROL_DT
from sgmorph.outputs import OutputError, new_file, write_text_atomic

if TYPE_CHECKING:
    from sgmorph.store import Store

FORMATS = ("urdf", "mjcf")
SUFFIXES = {"urdf": (".urdf",), "mjcf": (".xml", ".mjcf")}
WORLD = "world"
ROOT_LINKS = ("rootx", "rootz", "torso")
"""Names of the links the three virtual joints move (the first two are massless in effect)."""
ROOT_JOINT_NAMES = ("rootx", "rootz", "rooty")
VIRTUAL_INERTIA = 1e-9
"""Inertia (kg m²) MuJoCo gets for the two sliding virtual links, which PyBullet gives none."""
RESERVED = frozenset({WORLD, *ROOT_LINKS, *ROOT_JOINT_NAMES})
VIRTUAL_TRAVEL = 1000.0
"""The URDF's limits (m) of the two virtual slides, which the simulator leaves unlimited: URDF
needs a lower and upper on a prismatic joint (a missing one reads as 0, a joint that cannot
move), and an episode's robot stays within metres of its start."""
UNBOUNDED_SPEED = 1000.0
"""The URDF's velocity limit (m/s, or rad/s) of a joint the simulator sets no top speed for (the
virtual slides; a node joint without damping): URDF needs one, and ROS tools read 0 as a joint
that cannot move."""
TRANSMISSION = "transmission_interface/SimpleTransmission"
EFFORT_INTERFACE = "hardware_interface/EffortJointInterface"


class RobotFileError(SgmorphError):
    """A robot cannot be exported as asked (a node name the file needs for itself)."""


@dataclass(frozen=True)
class Pose:
    """A frame relative to another one: position (m) and quaternion (x, y, z, w), PyBullet's order."""

    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]


@dataclass(frozen=True)
class Shape:
    """One collision shape (and its look) in a link's frame: a capsule along its local z
    (`size` = radius, length between the caps' centres), a box (`size` = half extents) or the
    ground plane (no size)."""

    kind: str
    size: tuple[float, ...]
    pose: Pose
    rgba: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class Link:
    """A rigid body: its mass (kg), the diagonal of its inertia (kg m²) about the inertial frame
    `inertial` (in the link frame), its shapes and their sliding friction."""

    name: str
    mass: float
    inertia: tuple[float, float, float]
    inertial: Pose
    shapes: tuple[Shape, ...]
    friction: float


@dataclass(frozen=True)
class Joint:
    """A joint that moves `child` relative to `parent`: the child's frame in the parent's frame
    at q = 0 (`origin`), the axis in the child frame, the range (None: unlimited), the joint
    damping (N m s/rad), the motor's torque limit and spring stiffness (None: no motor), and the
    angle (rad about y) by which q = 0 turns the limb from hanging straight (None: not a node)."""

    name: str
    kind: str
    parent: str
    child: str
    origin: Pose
    axis: tuple[float, float, float]
    limits: tuple[float, float] | None
    damping: float
    max_torque: float | None
    stiffness: float | None
    rest_angle: float | None = None

    @property
    def max_velocity(self) -> float | None:
        """The motor's top speed (rad/s): where its full torque is spent on the joint's damping,
        max_torque / damping (the spring aside, the joint accelerates until then); None without
        a motor or without damping."""
        if self.max_torque is None or not self.damping:
            return None
        return self.max_torque / self.damping


@dataclass(frozen=True)
class Robot:
    """Everything the files say: the robot's links and joints, the terrain it is simulated on,
    the world's gravity and time step, and which robot it is."""

    family: str
    morphology: str
    design: tuple[float, ...]
    params: dict[str, float]
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    terrain: tuple[Shape, ...]
    terrain_friction: float
    gravity: tuple[float, float, float]
    timestep: float
    control_dt: float
    start_height: float

    @property
    def name(self) -> str:
        return f"{self.family}-{self.morphology}"

    @property
    def total_mass(self) -> float:
        return float(sum(link.mass for link in self.links))


def _pose(pos: Sequence[float], quat: Sequence[float]) -> Pose:
    return Pose(tuple(float(v) for v in pos), tuple(float(v) for v in quat))  # type: ignore[arg-type]


def describe_robot(morphology: Morphology, design: Sequence[float] | np.ndarray) -> Robot:
    """Build the robot in the env's world and read back what the files need (module docstring).
    A design that does not suit the morphology is a DesignError."""
    from sgmorph.sim.bullet import pybullet as p
    from sgmorph.sim.builder import limbs_for_design
    from sgmorph.sim.env import MorphEnv

    clash = sorted(set(morphology.graph.nodes) & RESERVED)
    if clash:
        raise RobotFileError(f"{morphology.family}/{morphology.id}: node name {clash[0]!r} is one the exported "
                             f"file uses for itself ({', '.join(sorted(RESERVED))}); rename the node to export it")
    env = MorphEnv(morphology, design, render_mode="rgb_array")  # validates the design
    try:
        client, body = env._client, env._robot  # the world episodes are simulated in
        params = p.getPhysicsEngineParameters(physicsClientId=client)
        colours = {v[1]: tuple(round(float(c), 6) for c in v[7]) for v in p.getVisualShapeData(body, physicsClientId=client)}
        names = [WORLD, *ROOT_LINKS, *morphology.graph.nodes]
        node_joints = {j["name"]: j for j in morphology.joints()}
        rests = {name: limb.rest_angle for name, limb in zip(morphology.graph.nodes, limbs_for_design(morphology, env.design))}
        # frames of the joints on the base are given in its centre-of-mass frame, which is where
        # the base stands in the world (the URDF's world link, MJCF's worldbody)
        inertial_frames = {-1: _pose(*p.getBasePositionAndOrientation(body, physicsClientId=client))}
        links, joints = [], []
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            info = p.getJointInfo(body, j, physicsClientId=client)
            dyn = p.getDynamicsInfo(body, j, physicsClientId=client)
            inertial = inertial_frames[j] = _pose(dyn[3], dyn[4])
            parent = int(info[16])
            base = inertial_frames[parent]
            x, y, z, w = info[15]  # getJointInfo reports the inverse of the frame's rotation
            origin = _compose(base, info[14], (-x, -y, -z, w))  # the child link frame in the parent link's
            shapes = []
            for shape in p.getCollisionShapeData(body, j, physicsClientId=client):
                if shape[2] != p.GEOM_CAPSULE:
                    raise RobotFileError(f"{morphology.family}/{morphology.id}: link {j} has a shape of PyBullet "
                                         f"type {shape[2]}; the exporter writes capsules only")
                pose = _compose(inertial, shape[5], shape[6])
                height, radius = float(shape[3][0]), float(shape[3][1])
                shapes.append(Shape("capsule", (radius, height), pose, colours.get(j)))
            name = names[j + 1]
            links.append(Link(name, float(dyn[0]), tuple(float(v) for v in dyn[2]), inertial,  # type: ignore[arg-type]
                              tuple(shapes), float(dyn[1])))
            node = node_joints.get(name)
            kind = "slide" if info[2] == p.JOINT_PRISMATIC else "hinge"
            joints.append(Joint(
                name=ROOT_JOINT_NAMES[j] if node is None else name, kind=kind, parent=names[parent + 1], child=name,
                origin=origin, axis=tuple(float(v) for v in info[13]),  # type: ignore[arg-type]
                limits=None if node is None else (float(node["range"][0]), float(node["range"][1])),
                damping=0.0 if node is None else float(node["damping"]),
                max_torque=None if node is None else float(node["max_torque"]),
                stiffness=None if node is None else float(node["stiffness"]),
                rest_angle=rests.get(name),
            ))
        terrain, terrain_friction = _terrain(p, client, body)
        return Robot(
            family=morphology.family, morphology=morphology.id, design=tuple(float(v) for v in env.design),
            params=morphology.design_space.as_dict(env.design), links=tuple(links), joints=tuple(joints),
            terrain=terrain, terrain_friction=terrain_friction,
            gravity=(float(params["gravityAccelerationX"]), float(params["gravityAccelerationY"]),
                     float(params["gravityAccelerationZ"])),
            timestep=float(params["fixedTimeStep"]), control_dt=float(CONTROL_DT), start_height=float(env.start_height),
        )
    finally:
        env.close()


def _compose(a: Pose, pos: Sequence[float], quat: Sequence[float]) -> Pose:
    """The frame (pos, quat), given in frame `a`, in a's parent frame (in double precision:
    PyBullet's multiplyTransforms rounds to float32)."""
    ax, ay, az, aw = a.quat
    bx, by, bz, bw = (float(v) for v in quat)
    u, v = np.array([ax, ay, az]), np.asarray(pos, dtype=np.float64)
    rotated = v + 2 * aw * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))
    product = (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
               aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)
    return _pose(np.asarray(a.pos) + rotated, product)


def _terrain(p: Any, client: int, robot: int) -> tuple[tuple[Shape, ...], float]:
    """The other bodies of the world: the ground plane and any blocks, and the lowest of their
    friction coefficients (build_terrain gives them all one)."""
    shapes, frictions = [], []
    for k in range(p.getNumBodies(physicsClientId=client)):
        other = p.getBodyUniqueId(k, physicsClientId=client)
        if other == robot:
            continue
        pos, quat = p.getBasePositionAndOrientation(other, physicsClientId=client)
        looks = p.getVisualShapeData(other, physicsClientId=client)
        rgba = tuple(round(float(c), 6) for c in looks[0][7]) if looks else None
        frictions.append(float(p.getDynamicsInfo(other, -1, physicsClientId=client)[1]))
        for shape in p.getCollisionShapeData(other, -1, physicsClientId=client):
            pose = _compose(_pose(pos, quat), shape[5], shape[6])
            if shape[2] == p.GEOM_PLANE:
                shapes.append(Shape("plane", (), pose))
            else:
                half = tuple(float(v) / 2 for v in shape[3])  # PyBullet reports a box's full extents
                shapes.append(Shape("box", half, pose, rgba))  # type: ignore[arg-type]
    return tuple(shapes), min(frictions)


# -- writing ---------------------------------------------------------------------------------


def _num(value: float) -> str:
    """A float as the shortest text that reads back to the same double (0.4, 6.25, 1e-3 -> 0.001)."""
    text = repr(float(value))
    return "0" if text in ("0.0", "-0.0") else text.removesuffix(".0")


def _nums(values: Sequence[float]) -> str:
    return " ".join(_num(v) for v in values)


def _rpy(quat: Sequence[float]) -> tuple[float, float, float]:
    """Roll, pitch, yaw (URDF's fixed-axis x-y-z angles) of a quaternion (x, y, z, w)."""
    x, y, z, w = quat
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _wxyz(quat: Sequence[float]) -> str:
    x, y, z, w = quat
    return _nums((w, x, y, z))


def _header(robot: Robot, fmt: str) -> str:
    """The comment at the top of both files: which robot, and what the simulator adds."""
    params = ", ".join(f"{k}={_num(v)}" for k, v in robot.params.items())
    motor = next(j for j in robot.joints if j.max_torque is not None)
    spring = ("each node joint has a spring (stiffness) towards its rest pose q = 0, and each motor takes a "
              "control in [-1, 1] times its gear (the torque limit)" if fmt == "mjcf" else
              "sgmorph's env applies the torque max_torque * action - stiffness * (q + control_dt * qdot) "
              "on each node joint (the limit's effort is max_torque; the spring has no URDF element)")
    return (f" {robot.name} exported by sgmorph: family {robot.family}, morphology {robot.morphology}, "
            f"design [{_nums(robot.design)}] ({params}). Joints rootx, rootz (slides) and rooty (hinge) are "
            f"the simulator's planar virtual joints; a real robot drops them and takes the torso as its base. "
            f"Joint angles are measured from each node's rest pose. Simulated with gravity {_nums(robot.gravity)}, "
            f"time step {_num(robot.timestep)} s, control step {_num(robot.control_dt)} s, torso start height "
            f"{_num(robot.start_height)} m (rootz). Motors: max_torque {_num(motor.max_torque or 0.0)}, stiffness "
            f"{_num(motor.stiffness or 0.0)}, damping {_num(motor.damping)}; {spring}. ")


def _text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def capsule_parts(shape: Shape) -> list[tuple[Pose, str, dict[str, str]]]:
    """A capsule in URDF's own shapes: a cylinder (radius, length between the caps' centres)
    and a sphere of the same radius at each end, as (pose in the link frame, URDF element,
    its attributes). Together they fill exactly the capsule's volume."""
    radius, length = shape.size
    ends = [_compose(shape.pose, (0.0, 0.0, sign * length / 2), (0.0, 0.0, 0.0, 1.0)) for sign in (-1.0, 1.0)]
    return [(shape.pose, "cylinder", {"radius": _num(radius), "length": _num(length)}),
            *((end, "sphere", {"radius": _num(radius)}) for end in ends)]


def urdf_text(robot: Robot) -> str:
    """The robot as URDF, in the standard's own elements (urdfdom's check_urdf reads it): each
    capsule a cylinder with a sphere at each end (capsule_parts), every node joint with its range,
    the motor's torque limit and top speed (Joint.max_velocity) and a transmission (a motor
    commanded in torque), and a comment saying where its q = 0 is. Friction is PyBullet's
    `<contact><lateral_friction>`, which other readers skip. The virtual slides get the limits
    VIRTUAL_TRAVEL and UNBOUNDED_SPEED and no effort: nothing drives them."""
    root = ET.Element("robot", name=robot.name)
    root.append(ET.Comment(_header(robot, "urdf")))
    ET.SubElement(root, "link", name=WORLD)
    for link in robot.links:
        el = ET.SubElement(root, "link", name=link.name)
        contact = ET.SubElement(el, "contact")
        ET.SubElement(contact, "lateral_friction", value=_num(link.friction))
        inertial = ET.SubElement(el, "inertial")
        ET.SubElement(inertial, "origin", xyz=_nums(link.inertial.pos), rpy=_nums(_rpy(link.inertial.quat)))
        ET.SubElement(inertial, "mass", value=_num(link.mass))
        ixx, iyy, izz = link.inertia
        ET.SubElement(inertial, "inertia", ixx=_num(ixx), ixy="0", ixz="0", iyy=_num(iyy), iyz="0", izz=_num(izz))
        for shape in link.shapes:
            for pose, kind, size in capsule_parts(shape):
                for tag in ("visual", "collision"):
                    part = ET.SubElement(el, tag)
                    ET.SubElement(part, "origin", xyz=_nums(pose.pos), rpy=_nums(_rpy(pose.quat)))
                    ET.SubElement(ET.SubElement(part, "geometry"), kind, size)
                    if tag == "visual" and shape.rgba is not None:
                        material = ET.SubElement(part, "material", name=f"{link.name}_colour")
                        ET.SubElement(material, "color", rgba=_nums(shape.rgba))
    for joint in robot.joints:
        kind = "prismatic" if joint.kind == "slide" else "revolute" if joint.limits is not None else "continuous"
        if joint.rest_angle is not None:
            root.append(ET.Comment(f" {joint.name}: q = 0 is the rest pose, the limb turned {_num(joint.rest_angle)} rad "
                                   "about y from straight (in line with its parent limb; on the torso, hanging "
                                   f"straight down); the straight limb is q = {_num(-joint.rest_angle)} "))
        el = ET.SubElement(root, "joint", name=joint.name, type=kind)
        ET.SubElement(el, "parent", link=joint.parent)
        ET.SubElement(el, "child", link=joint.child)
        ET.SubElement(el, "origin", xyz=_nums(joint.origin.pos), rpy=_nums(_rpy(joint.origin.quat)))
        ET.SubElement(el, "axis", xyz=_nums(joint.axis))
        if kind == "prismatic":
            ET.SubElement(el, "limit", effort="0", velocity=_num(UNBOUNDED_SPEED), lower=_num(-VIRTUAL_TRAVEL),
                          upper=_num(VIRTUAL_TRAVEL))
        elif kind == "revolute":
            lower, upper = joint.limits or (0.0, 0.0)  # revolute: it has limits
            ET.SubElement(el, "limit", effort=_num(joint.max_torque or 0.0), lower=_num(lower), upper=_num(upper),
                          velocity=_num(joint.max_velocity or UNBOUNDED_SPEED))
        ET.SubElement(el, "dynamics", damping=_num(joint.damping), friction="0")
    for joint in robot.joints:
        if joint.max_torque is not None:
            _transmission(root, joint.name)
    return _text(root)


def _transmission(root: ET.Element, joint: str) -> None:
    """A ROS transmission: the joint driven directly (reduction 1) by a motor commanded in torque."""
    el = ET.SubElement(root, "transmission", name=f"{joint}_transmission")
    ET.SubElement(el, "type").text = TRANSMISSION
    ET.SubElement(ET.SubElement(el, "joint", name=joint), "hardwareInterface").text = EFFORT_INTERFACE
    motor = ET.SubElement(el, "actuator", name=f"{joint}_motor")
    ET.SubElement(motor, "hardwareInterface").text = EFFORT_INTERFACE
    ET.SubElement(motor, "mechanicalReduction").text = "1"


def mjcf_text(robot: Robot) -> str:
    """The robot and its world as MJCF: the terrain, gravity and time step, bodies with the
    builder's inertials, joints with their ranges, damping and springs, and one motor per node
    (control in [-1, 1], gear = torque limit). Friction: MuJoCo takes the larger of two geoms'
    friction where PyBullet multiplies them, so every geom gets PyBullet's product. The robot
    does not collide with itself (PyBullet's default for a multibody): robot geoms have
    contype 1, conaffinity 0 and terrain geoms contype 0, conaffinity 1."""
    root = ET.Element("mujoco", model=robot.name)
    root.append(ET.Comment(_header(robot, "mjcf")))
    # boundinertia: the virtual links only slide, so their (zero) inertia never enters the motion,
    # but MuJoCo refuses a moving body without one
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="false",
                  boundinertia=_num(VIRTUAL_INERTIA))
    ET.SubElement(root, "option", timestep=_num(robot.timestep), gravity=_nums(robot.gravity))
    world = ET.SubElement(root, "worldbody")
    ground = min((link.friction for link in robot.links), default=1.0) * robot.terrain_friction
    for k, shape in enumerate(robot.terrain):
        common = {"pos": _nums(shape.pose.pos), "quat": _wxyz(shape.pose.quat), "friction": f"{_num(ground)} 0 0",
                  "contype": "0", "conaffinity": "1"}
        if shape.kind == "plane":
            ET.SubElement(world, "geom", name="ground", type="plane", size="0 0 0.05", **common)
        else:
            if shape.rgba is not None:
                common["rgba"] = _nums(shape.rgba)
            ET.SubElement(world, "geom", name=f"block{k}", type="box", size=_nums(shape.size), **common)
    bodies = {WORLD: world}
    links = {link.name: link for link in robot.links}
    for joint in robot.joints:
        link = links[joint.child]
        body = ET.SubElement(bodies[joint.parent], "body", name=link.name, pos=_nums(joint.origin.pos),
                             quat=_wxyz(joint.origin.quat))
        bodies[link.name] = body
        ET.SubElement(body, "inertial", pos=_nums(link.inertial.pos), quat=_wxyz(link.inertial.quat),
                      mass=_num(link.mass), diaginertia=_nums(link.inertia))
        attrs = {"name": joint.name, "type": joint.kind, "pos": "0 0 0", "axis": _nums(joint.axis),
                 "damping": _num(joint.damping)}
        if joint.limits is not None:
            attrs.update(limited="true", range=_nums(joint.limits))
        else:
            attrs["limited"] = "false"
        if joint.stiffness is not None:
            attrs.update(stiffness=_num(joint.stiffness), springref="0")
        ET.SubElement(body, "joint", attrs)
        for k, shape in enumerate(link.shapes):
            geom = {"name": f"{link.name}_geom{k}" if k else f"{link.name}_geom", "type": "capsule",
                    "size": f"{_num(shape.size[0])} {_num(shape.size[1] / 2)}", "pos": _nums(shape.pose.pos),
                    "quat": _wxyz(shape.pose.quat), "friction": f"{_num(link.friction * robot.terrain_friction)} 0 0",
                    "contype": "1", "conaffinity": "0"}
            if shape.rgba is not None:
                geom["rgba"] = _nums(shape.rgba)
            ET.SubElement(body, "geom", geom)
    actuator = ET.SubElement(root, "actuator")
    for joint in robot.joints:
        if joint.max_torque is not None:
            ET.SubElement(actuator, "motor", name=joint.name, joint=joint.name, gear=_num(joint.max_torque),
                          ctrllimited="true", ctrlrange="-1 1")
    keyframe = ET.SubElement(root, "keyframe")
    start = [0.0] * len(robot.joints)
    start[1] = robot.start_height
    ET.SubElement(keyframe, "key", name="start", qpos=_nums(start))
    return _text(root)


def robot_file_path(path: str | Path, fmt: str, force: bool = False) -> Path:
    """`path` if its name suits the format (.urdf; .xml or .mjcf for MJCF) and a new file may be
    written there (outputs.new_file: an existing folder we write in, no file there unless
    `force`); OutputError otherwise, checked before any work."""
    target = Path(path)
    if target.is_dir():
        raise OutputError(f"{target}: is a folder; give a file name")
    if target.suffix.lower() not in SUFFIXES[fmt]:
        raise OutputError(f"{target}: a {fmt.upper()} file's name must end in {' or '.join(SUFFIXES[fmt])}")
    return new_file(target, force)


def export_robot(morphology: Morphology, design: Sequence[float] | np.ndarray, fmt: str,
                 path: str | Path | None = None, force: bool = False) -> dict[str, Any]:
    """Write the robot (G, ξ) as `fmt` ("urdf" or "mjcf") to `path` (default
    `<family>-<morphology>.urdf` / `.xml`), atomically; an existing file only with `force`
    (robot_file_path); return what was written."""
    if fmt not in FORMATS:
        raise RobotFileError(f"format {fmt!r}: a robot is exported as {' or '.join(FORMATS)}")
    target = robot_file_path(path if path is not None else f"{morphology.family}-{morphology.id}{SUFFIXES[fmt][0]}",
                             fmt, force)
    robot = describe_robot(morphology, design)
    written = write_text_atomic(target, urdf_text(robot) if fmt == "urdf" else mjcf_text(robot))
    return {"path": str(written), "format": fmt, "family": robot.family, "morphology": robot.morphology,
            "design": list(robot.design), "params": robot.params, "total_mass": robot.total_mass,
            "joints": len(robot.joints), "links": len(robot.links) + 1}


def proposed_robot(store: Store, proposal_set: str, rank: int) -> tuple[Morphology, np.ndarray]:
    """The robot and design ranked `rank` in the recorded proposal set `proposal_set` (`propose`
    writes them to the store's proposals); RobotFileError when the store has no such row."""
    from sgmorph.morphology import find_family

    store.check_exists()
    quoted = proposal_set.replace("'", "''")
    rows = store.query(f"SELECT rank, family, morphology, design FROM proposals WHERE proposal_set = '{quoted}' "
                       "ORDER BY rank")
    if not rows:
        raise RobotFileError(f"{store.root}: no proposal set {proposal_set!r} (list them: sgmorph store query "
                             "\"SELECT DISTINCT proposal_set, family, created_at FROM proposals\")")
    row = next((r for r in rows if r["rank"] == rank), None)
    if row is None:
        ranks = sorted({int(r["rank"]) for r in rows})
        raise RobotFileError(f"proposal set {proposal_set!r} has no rank {rank} (its ranks: {', '.join(map(str, ranks))})")
    morphology = find_family(str(row["family"]), store).morphology(str(row["morphology"]))
    return morphology, morphology.validate_design(row["design"])
