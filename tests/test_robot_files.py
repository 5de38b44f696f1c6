"""`sgmorph export --format urdf|mjcf`: the files checked with readers that are not ours.

PyBullet's loadURDF must give the builder's masses, joints, axes, limits and shapes and, under the
same torques, the builder's trajectory; parsers that follow the URDF standard (yourdfpy, urdfdom's
check_urdf) must accept the URDF; MuJoCo must compile the MJCF with the same total mass, joints
and ranges. The builder's robot is always the reference: built by sgmorph.sim.builder in a world
like the env's, never read from the exported file.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from sgmorph.morphology import get_morphology
from sgmorph.sim.bullet import pybullet as p
from sgmorph.sim.builder import ROOT_JOINTS, build_robot, build_terrain, limbs_for_design
from sgmorph.sim.robot_files import ROOT_JOINT_NAMES, VIRTUAL_TRAVEL, describe_robot, mjcf_text, urdf_text
from sgmorph.store import Store
from sgmorph_cli.app import app
from tests.test_cli_sim import one_line_error

ROBOTS = [("halfcheetah", "hc4"), ("crawler", "cr5b"), ("multiped", "mp6t"), ("multiped-stairs", "mp4q")]

TOLERANCE = 1e-6
"""Largest joint-position difference (rad, and m for the slides) allowed between the builder's
robot and the exported URDF's under the same torques over TRAJECTORY_STEPS control steps, in the
air (AIR_HEIGHT: the URDF's capsules are cylinders with spheres at the ends, the same volume but
other contact code, see test_pybullet_reads_each_capsule_as_a_cylinder_and_two_spheres). The
file holds every number as the shortest decimal that reads back to the same double, so the two
bodies differ only by the rounding of rpy angles into quaternions (about 1e-16); joint limits
amplify that in these runs. A 1 % change of one joint's damping or of
the torso's mass moves the trajectory by more than 1e-3 in the same runs
(test_a_one_percent_change_is_far_outside_the_tolerance), so 1e-6 separates the two by three
orders of magnitude either way."""
TRAJECTORY_STEPS = 120
AIR_HEIGHT = 25.0
"""Torso height (m) above the start height at which the trajectory runs start: the robot falls
about 19 m in TRAJECTORY_STEPS and never reaches the ground."""
TRAJECTORY_ROBOTS = [("halfcheetah", "hc4"), ("crawler", "cr4"), ("multiped", "mp4b"), ("multiped-stairs", "mp4q")]
"""Robots whose contacts do not branch on rounding within TRAJECTORY_STEPS. mp6t is left out: with
six legs on the ground its contact solver picks a different branch after about 50 steps on a
rounding difference, and so does the builder's own robot in a world whose bodies were created in
another order (its trajectories then differ by about 0.05 from each other)."""


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, list(args))


def design_of(family: str, morphology: str, seed: int = 3) -> np.ndarray:
    return get_morphology(family, morphology).design_space.sample(seed=seed)


def world(robot_gravity: tuple[float, float, float], timestep: float, family: str, morphology: str) -> int:
    client = p.connect(p.DIRECT)
    p.setGravity(*robot_gravity, physicsClientId=client)
    p.setPhysicsEngineParameter(fixedTimeStep=timestep, numSubSteps=1, physicsClientId=client)
    build_terrain(client, get_morphology(family, morphology))
    return client


def load_urdf(client: int, path: Path) -> int:
    """The export as a PyBullet user loads it (docs/deploy.md): inertia from the file, fixed
    base, no link damping, motors released."""
    body = p.loadURDF(str(path), useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
                      physicsClientId=client)
    n = p.getNumJoints(body, physicsClientId=client)
    for j in range(-1, n):
        p.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=client)
    p.setJointMotorControlArray(body, list(range(n)), p.VELOCITY_CONTROL, forces=[0.0] * n, physicsClientId=client)
    return body


def total_mass(client: int, body: int) -> float:
    return sum(p.getDynamicsInfo(body, j, physicsClientId=client)[0] for j in range(-1, p.getNumJoints(body, physicsClientId=client)))


def builder_joint_names(family: str, morphology: str) -> list[str]:
    return [*ROOT_JOINT_NAMES, *get_morphology(family, morphology).graph.nodes]


def by_name(client: int, body: int) -> dict[str, int]:
    return {p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
            for j in range(p.getNumJoints(body, physicsClientId=client))}


def write_urdf(tmp_path: Path, family: str, morphology: str, design: np.ndarray) -> Path:
    path = tmp_path / f"{family}-{morphology}.urdf"
    result = invoke("export", "--env", family, "--morphology", morphology, "--design", ",".join(map(repr, design.tolist())),
                    "--format", "urdf", "-o", str(path), "--force", "--store", str(tmp_path / "no-store"))
    assert result.exit_code == 0, result.output
    return path


@pytest.mark.parametrize(("family", "morphology"), ROBOTS)
def test_pybullet_reads_the_builders_masses_joints_axes_and_limits(tmp_path: Path, family: str, morphology: str) -> None:
    m = get_morphology(family, morphology)
    design = design_of(family, morphology)
    path = write_urdf(tmp_path, family, morphology, design)
    built = p.connect(p.DIRECT)
    loaded = p.connect(p.DIRECT)
    try:
        a = build_robot(built, m, design)
        b = load_urdf(loaded, path)
        assert total_mass(loaded, b) == pytest.approx(total_mass(built, a), rel=1e-12)
        names = by_name(loaded, b)
        assert sorted(names) == sorted(builder_joint_names(family, morphology))
        for j, name in enumerate(builder_joint_names(family, morphology)):
            ja, jb = p.getJointInfo(a, j, physicsClientId=built), p.getJointInfo(b, names[name], physicsClientId=loaded)
            assert jb[2] == ja[2]  # joint type
            np.testing.assert_allclose(jb[13], ja[13], atol=1e-12)  # axis in the child frame
            da, db = p.getDynamicsInfo(a, j, physicsClientId=built), p.getDynamicsInfo(b, names[name], physicsClientId=loaded)
            assert db[0] == pytest.approx(da[0], rel=1e-12)  # link mass
            np.testing.assert_allclose(db[2], da[2], rtol=1e-12)  # inertia diagonal, with the rotor inertia
            parent = jb[16]
            expected_parent = builder_joint_names(family, morphology)[ja[16]] if ja[16] >= 0 else None
            assert (p.getJointInfo(b, parent, physicsClientId=loaded)[1].decode() if parent >= 0 else None) == expected_parent
            if j >= ROOT_JOINTS:  # node joints: the simulator's limits, damping and motor limit
                node = m.joints()[j - ROOT_JOINTS]
                assert (jb[8], jb[9]) == tuple(node["range"]) and jb[6] == node["damping"]
                assert jb[10] == node["max_torque"]
            else:
                assert jb[6] == 0.0  # no damping
                if jb[2] == p.JOINT_PRISMATIC:  # the slides: limits far beyond any episode (URDF needs them)
                    assert (jb[8], jb[9]) == (-VIRTUAL_TRAVEL, VIRTUAL_TRAVEL)
                else:
                    assert jb[8] > jb[9]  # the pitch: no limit (PyBullet: lower above upper)
        # the rest pose: every link where the builder puts it
        for c, body in ((built, a), (loaded, b)):
            for j in range(p.getNumJoints(body, physicsClientId=c)):
                p.resetJointState(body, j, 0.0, 0.0, physicsClientId=c)
        for j, name in enumerate(builder_joint_names(family, morphology)):
            sa = p.getLinkState(a, j, computeForwardKinematics=True, physicsClientId=built)
            sb = p.getLinkState(b, names[name], computeForwardKinematics=True, physicsClientId=loaded)
            np.testing.assert_allclose(sb[4], sa[4], atol=1e-12)  # link frame position
            np.testing.assert_allclose(sb[0], sa[0], atol=1e-12)  # centre of mass
    finally:
        p.disconnect(built)
        p.disconnect(loaded)


def trajectory_gap(tmp_path: Path, family: str, morphology: str, edit=None) -> float:  # type: ignore[no-untyped-def]
    """Largest joint-position difference between the builder's robot and the exported URDF's
    (after `edit` of its text) under one random torque sequence that hits the joint limits."""
    m = get_morphology(family, morphology)
    design = design_of(family, morphology)
    robot = describe_robot(m, design)
    path = write_urdf(tmp_path, family, morphology, design)
    if edit is not None:
        path.write_text(edit(path.read_text()))
    ca, cb = (world(robot.gravity, robot.timestep, family, morphology) for _ in range(2))
    try:
        a, b = build_robot(ca, m, design), load_urdf(cb, path)
        names = by_name(cb, b)
        order = [names[n] for n in builder_joint_names(family, morphology)]
        for c, body, joint in ((ca, a, 1), (cb, b, order[1])):
            p.resetJointState(body, joint, robot.start_height + AIR_HEIGHT, 0.0, physicsClientId=c)
        torques = np.random.default_rng(0).uniform(-1.5, 1.5, (TRAJECTORY_STEPS, m.dof)) * m.motor["max_torque"]
        substeps = int(round(robot.control_dt / robot.timestep))
        gap = reach = 0.0
        for tau in torques:
            for c, body, joints in ((ca, a, list(range(ROOT_JOINTS, ROOT_JOINTS + m.dof))), (cb, b, order[ROOT_JOINTS:])):
                p.setJointMotorControlArray(body, joints, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=c)
                for _ in range(substeps):
                    p.stepSimulation(physicsClientId=c)
            qa = np.array([s[0] for s in p.getJointStates(a, list(range(len(order))), physicsClientId=ca)])
            qb = np.array([s[0] for s in p.getJointStates(b, order, physicsClientId=cb)])
            gap = max(gap, float(np.abs(qa - qb).max()))
            reach = max(reach, float(np.abs(qa[ROOT_JOINTS:]).max()))
        assert reach > 0.5  # the torques drove joints to their limits (±0.6)
        assert not p.getContactPoints(physicsClientId=ca)  # still in the air
        return gap
    finally:
        p.disconnect(ca)
        p.disconnect(cb)


@pytest.mark.parametrize(("family", "morphology"), TRAJECTORY_ROBOTS)
def test_the_same_torques_give_the_builders_trajectory(tmp_path: Path, family: str, morphology: str) -> None:
    assert trajectory_gap(tmp_path, family, morphology) <= TOLERANCE


@pytest.mark.parametrize(("family", "morphology"), ROBOTS)
def test_pybullet_reads_each_capsule_as_a_cylinder_and_two_spheres(tmp_path: Path, family: str, morphology: str) -> None:
    """The ground touches the same volume: each of the builder's capsules is, in the loaded URDF,
    a cylinder of its radius and length between the caps' centres, in its frame, and a sphere of
    its radius at each end."""
    m = get_morphology(family, morphology)
    design = design_of(family, morphology)
    path = write_urdf(tmp_path, family, morphology, design)
    built, loaded = p.connect(p.DIRECT), p.connect(p.DIRECT)
    try:
        a, b = build_robot(built, m, design), load_urdf(loaded, path)
        names = by_name(loaded, b)
        for j, name in enumerate(builder_joint_names(family, morphology)):
            capsules = p.getCollisionShapeData(a, j, physicsClientId=built)
            parts = p.getCollisionShapeData(b, names[name], physicsClientId=loaded)
            assert len(parts) == 3 * len(capsules)
            for capsule, (cylinder, *spheres) in zip(capsules, (parts[k:k + 3] for k in range(0, len(parts), 3))):
                assert capsule[2] == p.GEOM_CAPSULE and cylinder[2] == p.GEOM_CYLINDER
                length, radius = capsule[3][:2]
                assert cylinder[3][:2] == pytest.approx((length, radius), rel=1e-12)
                np.testing.assert_allclose(cylinder[5], capsule[5], atol=1e-12)
                np.testing.assert_allclose(np.abs(cylinder[6]), np.abs(capsule[6]), atol=1e-12)
                axis = np.array(p.getMatrixFromQuaternion(capsule[6])).reshape(3, 3)[:, 2]
                ends = sorted(tuple(np.round(np.array(capsule[5]) + sign * length / 2 * axis, 9)) for sign in (-1, 1))
                assert sorted(tuple(np.round(s[5], 9)) for s in spheres) == ends
                assert all(s[2] == p.GEOM_SPHERE and s[3][0] == pytest.approx(radius, rel=1e-12) for s in spheres)
    finally:
        p.disconnect(built)
        p.disconnect(loaded)


def test_the_urdf_follows_the_standard(tmp_path: Path) -> None:
    """What ROS tools read: only the standard's shapes, velocity limits from the motor model,
    one transmission per motor, where q = 0 is; yourdfpy and urdfdom's check_urdf accept it."""
    import xml.etree.ElementTree as ET

    import yourdfpy

    m = get_morphology("crawler", "cr5b")
    design = design_of("crawler", "cr5b")
    path = write_urdf(tmp_path, "crawler", "cr5b", design)
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    assert urdf.validate()
    shapes = {name for link in urdf.robot.links for part in [*link.visuals, *link.collisions]
              for name in ("box", "cylinder", "sphere", "mesh", "capsule") if getattr(part.geometry, name, None) is not None}
    assert shapes == {"cylinder", "sphere"}
    joints = {j.name: j for j in urdf.robot.joints}
    for node in m.joints():
        joint = joints[node["name"]]
        assert joint.type == "revolute" and (joint.limit.lower, joint.limit.upper) == tuple(node["range"])
        assert joint.limit.velocity == node["max_torque"] / node["damping"] and joint.limit.effort == node["max_torque"]
    for name in ("rootx", "rootz"):
        limit = joints[name].limit
        assert joints[name].type == "prismatic" and limit.velocity > 0 and limit.lower < -100 and limit.upper > 100
    root = ET.parse(path).getroot()
    driven = [t.find("joint").get("name") for t in root.iter("transmission")
              if t.findtext("type") == "transmission_interface/SimpleTransmission"
              and t.find("actuator").findtext("mechanicalReduction") == "1"]
    assert driven == list(m.graph.nodes)
    rests = [limb.rest_angle for limb in limbs_for_design(m, design)]
    text = path.read_text()
    for node, rest in zip(m.graph.nodes, rests):
        assert f"{node}: q = 0 is the rest pose, the limb turned {rest!r} rad" in text
    check_urdf = shutil.which("check_urdf")
    if check_urdf is None:
        pytest.skip("urdfdom's check_urdf is not installed (apt-get install liburdfdom-tools)")
    run = subprocess.run([check_urdf, str(path)], capture_output=True, text=True, check=False)
    assert "Successfully Parsed XML" in run.stdout and "rror" not in run.stdout + run.stderr, run.stdout + run.stderr
    capsule = tmp_path / "capsule.urdf"
    capsule.write_text(text.replace("<cylinder", "<capsule", 1))  # the check can fail: capsules are not URDF
    bad = subprocess.run([check_urdf, str(capsule)], capture_output=True, text=True, check=False)
    assert "Could not parse visual element for Link [torso]" in bad.stderr  # urdfdom drops it, and says so


def test_a_one_percent_change_is_far_outside_the_tolerance(tmp_path: Path) -> None:
    """The trajectory test can fail: a URDF 1 % off in one place leaves the tolerance far behind."""
    def damping(text: str) -> str:
        return text.replace('damping="4.5"', 'damping="4.545"', 1)

    def torso_mass(text: str) -> str:
        return re.sub(r'(<link name="torso">.*?<mass value=")([0-9.]+)', lambda g: g[1] + repr(float(g[2]) * 1.01),
                      text, count=1, flags=re.S)

    for edit in (damping, torso_mass):
        assert trajectory_gap(tmp_path, "halfcheetah", "hc4", edit) > 1000 * TOLERANCE


@settings(max_examples=12, deadline=None)
@given(robot=st.sampled_from(ROBOTS), unit=st.lists(st.floats(0.0, 1.0), min_size=12, max_size=12))
def test_mujoco_compiles_the_mjcf_with_the_builders_mass_joints_and_ranges(robot: tuple[str, str], unit: list[float]) -> None:
    family, morphology = robot
    m = get_morphology(family, morphology)
    design = m.design_space.denormalise(np.array(unit[: m.design_space.dim]))
    model = mujoco.MjModel.from_xml_string(mjcf_text(describe_robot(m, design)))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # the rest pose, qpos = 0, as the builder makes it
    client = p.connect(p.DIRECT)
    try:
        body = build_robot(client, m, design)
        assert float(model.body_mass.sum()) == pytest.approx(total_mass(client, body), rel=1e-12)
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            frame, com = (p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=client)[k] for k in (4, 0))
            # body j + 1 is the builder's link j; getLinkState reports in float32 (6e-8 at 1 m)
            np.testing.assert_allclose(data.xpos[j + 1], frame, rtol=0, atol=1e-6)
            np.testing.assert_allclose(data.xipos[j + 1], com, rtol=0, atol=1e-6)
    finally:
        p.disconnect(client)
    limbs = limbs_for_design(m, design)
    capsules = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert [tuple(model.geom_size[g][:2]) for g in capsules] == [
        (m.torso["radius"], m.torso["length"] / 2), *((m.limb["radius"], limb.length / 2) for limb in limbs)]
    assert model.njnt == ROOT_JOINTS + m.dof
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    assert names == builder_joint_names(family, morphology)
    assert list(model.jnt_type) == [mujoco.mjtJoint.mjJNT_SLIDE] * 2 + [mujoco.mjtJoint.mjJNT_HINGE] * (1 + m.dof)
    assert not model.jnt_limited[:ROOT_JOINTS].any() and model.jnt_limited[ROOT_JOINTS:].all()
    np.testing.assert_array_equal(model.jnt_range[ROOT_JOINTS:], [node["range"] for node in m.joints()])
    np.testing.assert_array_equal(model.dof_damping[ROOT_JOINTS:], [node["damping"] for node in m.joints()])
    np.testing.assert_array_equal(model.jnt_stiffness[ROOT_JOINTS:], [node["stiffness"] for node in m.joints()])
    assert model.nu == m.dof and (model.actuator_gear[:, 0] == m.motor["max_torque"]).all()


@pytest.mark.parametrize(("family", "morphology"), [("halfcheetah", "hc4"), ("multiped-stairs", "mp4q")])
def test_mujoco_simulates_the_mjcf_in_its_world(family: str, morphology: str) -> None:
    """From the file's start key, two seconds of full torque on every motor: the robot stays on
    the terrain (the stairs are there: their blocks are geoms), its state finite."""
    m = get_morphology(family, morphology)
    robot = describe_robot(m, design_of(family, morphology))
    model = mujoco.MjModel.from_xml_string(mjcf_text(robot))
    steps = m.terrain.get("steps", 0)
    assert model.ngeom == 1 + steps + len(robot.links) - 2  # the ground, the blocks, a capsule per real link
    assert model.opt.timestep == robot.timestep and tuple(model.opt.gravity) == robot.gravity
    terrain = m.terrain
    boxes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    assert len(boxes) == steps
    for k, g in enumerate(sorted(boxes, key=lambda g: model.geom_pos[g][0])):  # the steps of build_terrain
        (x, _, z), (hx, _, hz) = model.geom_pos[g], model.geom_size[g]
        start = terrain["start"] + k * terrain["step_length"]
        assert (x - hx, x + hx) == pytest.approx((start, start + terrain["step_length"]))
        assert (z - hz, z + hz) == pytest.approx((0.0, (k + 1) * terrain["step_height"]))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    assert data.qpos[1] == robot.start_height
    data.ctrl[:] = 1.0
    for _ in range(int(2.0 / robot.timestep)):
        mujoco.mj_step(model, data)
    assert np.isfinite(data.qpos).all() and 0.0 < data.qpos[1] < 2 * robot.start_height


def test_export_matches_the_readme(tmp_path: Path) -> None:
    out = tmp_path / "hc4.urdf"
    result = invoke("export", "--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3",
                    "--format", "urdf", "-o", str(out), "--json", "--store", str(tmp_path / "store"))
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert shown["path"] == str(out) and shown["design"] == [0.4, 0.3, 0.5, 0.3] and shown["joints"] == 7
    assert out.read_text().startswith('<?xml version="1.0" encoding="utf-8"?>\n<robot name="halfcheetah-hc4">')
    assert not (tmp_path / "store").exists()  # exporting a given robot writes nothing to the store
    mj = tmp_path / "hc4.xml"
    result = invoke("export", "--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3",
                    "--format", "mjcf", "-o", str(mj), "--store", str(tmp_path / "store"))
    assert result.exit_code == 0 and f"wrote {mj}" in result.output
    assert mujoco.MjModel.from_xml_path(str(mj)).njnt == 7


def proposal_store(tmp_path: Path) -> tuple[Path, str, list[np.ndarray]]:
    root = tmp_path / "store"
    m = get_morphology("crawler", "cr3")
    designs = [m.design_space.sample(seed=s) for s in (1, 2)]
    pset = Store(root).append_proposals([
        {"rank": r, "family": "crawler", "morphology": "cr3", "dof": 3, "design": x.tolist(),
         "params": m.design_space.as_dict(x), "score": 1.0 / r, "model_id": "m1"} for r, x in zip((1, 2), designs)])
    return root, pset, designs


def test_export_a_recorded_proposal(tmp_path: Path) -> None:
    root, pset, designs = proposal_store(tmp_path)
    out = tmp_path / "cr3.xml"
    result = invoke("export", "--proposal", pset, "--rank", "2", "--format", "mjcf", "-o", str(out), "--json",
                    "--store", str(root))
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert (shown["family"], shown["morphology"]) == ("crawler", "cr3") and shown["design"] == designs[1].tolist()
    m = get_morphology("crawler", "cr3")
    assert out.read_text() == mjcf_text(describe_robot(m, designs[1]))
    default = tmp_path / "best.urdf"
    assert invoke("export", "--proposal", pset, "--format", "urdf", "-o", str(default), "--store", str(root)).exit_code == 0
    assert default.read_text() == urdf_text(describe_robot(m, designs[0]))  # --rank 1 by default


@pytest.mark.parametrize(("args", "status", "message"), [
    (["--env", "halfcheetah", "--morphology", "hc9", "--design", "0.4,0.4", "--format", "urdf"], 1,
     "family 'halfcheetah' has no morphology 'hc9'"),
    (["--env", "nofamily", "--morphology", "hc4", "--design", "0.4", "--format", "mjcf"], 1, "unknown family 'nofamily'"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.9", "--format", "urdf"], 1,
     "fshin.length=0.9 is outside [0.2, 0.6]"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3", "--format", "urdf"], 1, "design"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,x", "--format", "urdf"], 2,
     "--design must be 'random' or comma-separated numbers"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "random", "--format", "urdf"], 2, "not 'random'"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--format", "urdf", "-o", "{tmp}/hc4.xml"],
     1, "a URDF file's name must end in .urdf"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--format", "mjcf", "-o", "{tmp}"],
     1, "is a folder; give a file name"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--format", "mjcf",
      "-o", "/proc/hc4.xml"], 1, "/proc/hc4.xml: cannot write in /proc (a virtual proc file system, where no files "
     "can be made)"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--format", "urdf",
      "-o", "{tmp}/nonexist/dir/hc4.urdf"], 1, "/nonexist/dir does not exist (create it first)"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--format", "urdf",
      "-o", "{tmp}/mine.urdf"], 1, "mine.urdf: exists already (--force replaces it)"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--format", "sdf"], 2,
     "must be one of onnx, urdf, mjcf"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3"], 2, "export needs --model"),
    (["--env", "halfcheetah", "--format", "urdf"], 2, "a robot is --env, --morphology and --design together"),
    (["--model", "m1", "--format", "mjcf"], 2, "leave out --model"),
    (["--model", "m1", "--env", "halfcheetah"], 2, "leave out --env"),
    (["--format", "onnx"], 2, "give --model"),
    (["--proposal", "p1", "--env", "crawler", "--format", "urdf"], 2, "--proposal names the robot: leave out --env"),
    (["--env", "halfcheetah", "--morphology", "hc4", "--design", "0.4,0.3,0.5,0.3", "--rank", "2", "--format", "urdf"],
     2, "--rank picks a design of --proposal"),
    (["--proposal", "{pset}", "--rank", "0", "--format", "urdf"], 2, "Invalid value for '--rank'"),
    (["--proposal", "nope", "--format", "urdf"], 1, "no proposal set 'nope'"),
    (["--proposal", "{pset}", "--rank", "5", "--format", "urdf"], 1, "has no rank 5 (its ranks: 1, 2)"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, args: list[str], status: int, message: str) -> None:
    root, pset, _ = proposal_store(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.urdf").write_text("<robot name='mine'/>")
    args = [a.replace("{tmp}", str(out)).replace("{pset}", pset) for a in args]
    if "-o" not in args:
        args += ["-o", str(out / ("robot.urdf" if "urdf" in args else "robot.xml"))]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    line = one_line_error(invoke("export", *args, "--store", str(root)), status)
    assert message in line
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_force_replaces_an_existing_file(tmp_path: Path) -> None:
    out = tmp_path / "mine.urdf"
    out.write_text("<robot name='mine'/>")
    args = ["export", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.4,0.3", "--format", "urdf",
            "-o", str(out), "--store", str(tmp_path / "store")]
    assert invoke(*args).exit_code == 1 and out.read_text() == "<robot name='mine'/>"
    result = invoke(*args, "--force")
    assert result.exit_code == 0, result.output
    assert out.read_text() == urdf_text(describe_robot(get_morphology("halfcheetah", "hc2"), [0.4, 0.3]))


def test_a_proposal_needs_a_store(tmp_path: Path) -> None:
    line = one_line_error(invoke("export", "--proposal", "p1", "--format", "urdf", "-o", str(tmp_path / "r.urdf"),
                                 "--store", str(tmp_path / "none")))
    assert "no store at" in line and not list(tmp_path.iterdir())


def test_a_node_named_like_a_virtual_joint_is_refused(tmp_path: Path) -> None:
    """The files name the virtual joints and links rootx, rootz, rooty, world and torso; a node of
    one of those names would make two joints or links of one name."""
    spec = json.loads((Path(__file__).parent.parent / "sgmorph" / "morphology" / "families" / "halfcheetah.json").read_text())
    spec["name"] = "rootcheetah"
    spec["morphologies"] = [{"id": "rc2", "nodes": [{"name": "rooty", "parent": "torso", "mount": 1.0, "rest_angle": -0.45},
                                                     {"name": "back", "parent": "torso", "mount": -1.0, "rest_angle": 0.45}]}]
    family = tmp_path / "rootcheetah.json"
    family.write_text(json.dumps(spec))
    out = tmp_path / "rc2.urdf"
    line = one_line_error(invoke("export", "--env", str(family), "--morphology", "rc2", "--design", "0.4,0.4",
                                 "--format", "urdf", "-o", str(out), "--store", str(tmp_path / "store")))
    assert "node name 'rooty' is one the exported file uses for itself" in line and "rename the node" in line
    assert not out.exists() and not (tmp_path / "store").exists()
