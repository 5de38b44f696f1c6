"""Write episodes as a lab would record them — ROS 2 bags (.db3 / .mcap), CSV, Parquet,
D4RL- or Minari-style HDF5 — to make the sample recordings in datasets/, the round-trip
tests and the import benchmark. The inverse of the import normalisation."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from sgmorph.morphology import Morphology
from sgmorph.morphology.task import ANGULAR_VELOCITY_SCALE, CONTROL_DT, JOINT_VELOCITY_SCALE, LINEAR_VELOCITY_SCALE
from sgmorph.store import Episode

COMMAND_MSG = "sgmorph_msgs/msg/MotorCommand"
COMMAND_DEF = "builtin_interfaces/Time stamp\nstring[] name\nfloat64[] command\n"
"""A custom message type for motor commands, as labs often have (registered from its .msg text)."""
START_HEIGHT = 0.6
"""Torso height (m) at the start of an exported episode (the import subtracts the first value)."""
BAG_START_NS = 1_700_000_000 * 10**9
EPISODE_GAP_S = 1.0


def joint_name(node: str) -> str:
    """The recorded name of a node's joint in exported files (not the node name itself, so the
    mapping's node -> joint table is exercised)."""
    return f"{node}_joint"


def states(ep: Episode) -> tuple[np.ndarray, np.ndarray]:
    """All T+1 states of an episode: global [T+1, 5], nodes [T+1, N, 2]."""
    return (np.concatenate([ep.obs_global, ep.next_obs_global[-1:]]).astype(np.float64),
            np.concatenate([ep.obs_nodes, ep.next_obs_nodes[-1:]]).astype(np.float64))


def physical(ep: Episode, morphology: Morphology) -> dict[str, np.ndarray]:
    """SI values of every state (height m, velocities m/s and rad/s, joint angles rad from rest)."""
    g, n = states(ep)
    return {
        "height": g[:, 0] + START_HEIGHT, "x_velocity": g[:, 1] / LINEAR_VELOCITY_SCALE, "pitch": g[:, 2],
        "pitch_velocity": g[:, 3] / ANGULAR_VELOCITY_SCALE, "z_velocity": g[:, 4] / LINEAR_VELOCITY_SCALE,
        "q": n[:, :, 0] * float(morphology.motor["range"]), "qd": n[:, :, 1] / JOINT_VELOCITY_SCALE,
    }


def _upsample(t_steps: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of step values [T+1, ...] at times t (a sensor sampling faster)."""
    flat = values.reshape(len(values), -1)
    out = np.stack([np.interp(t, t_steps, flat[:, i]) for i in range(flat.shape[1])], axis=1)
    return out.reshape(len(t), *values.shape[1:])


def write_rosbag(path: str | Path, morphology: Morphology, episodes: Sequence[Episode], storage: str = "sqlite3",
                 joint_hz: float = 500.0, imu_hz: float = 200.0, odom_hz: float | None = None,
                 command_topic: bool = True) -> Path:
    """A ROS 2 bag: /joint_states (JointState), /imu (Imu), /odom (Odometry) sampled at their
    own rates, /motor_command (custom MotorCommand) and /reward (Float64) once per step;
    episodes one after another with a 1 s gap. Without `command_topic`, as drivers that publish
    no commands record them, the torque of each step's command (N·m) is JointState's effort."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(COMMAND_DEF, COMMAND_MSG))
    T = ts.types
    names = [joint_name(n) for n in morphology.graph.nodes]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    dt_ns = CONTROL_DT * 1e9
    path = Path(path)

    def header(t: int) -> object:
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="base")

    def clock(start: int, end: int, hz: float) -> np.ndarray:
        return start + np.round(np.arange(int(np.floor((end - start) * hz / 1e9 + 1e-6)) + 1) * (1e9 / hz)).astype(np.int64)

    with Writer(path, version=9, storage_plugin=plugin) as bag:
        conns = {
            "/joint_states": bag.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts),
            "/imu": bag.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts),
            "/odom": bag.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts),
            "/reward": bag.add_connection("/reward", "std_msgs/msg/Float64", typestore=ts),
        }
        if command_topic:
            conns["/motor_command"] = bag.add_connection("/motor_command", COMMAND_MSG, typestore=ts)
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        zeros9, cov36 = np.zeros(9), np.zeros(36)
        start = BAG_START_NS
        for ep in episodes:
            phys = physical(ep, morphology)
            t_steps = start + np.round(np.arange(len(ep) + 1) * dt_ns).astype(np.int64)
            end = int(t_steps[-1])
            messages: list[tuple[int, str, object]] = []
            tj = clock(start, end, joint_hz)
            q, qd = _upsample(t_steps, phys["q"], tj), _upsample(t_steps, phys["qd"], tj)
            step = np.clip(np.searchsorted(t_steps, tj, side="right") - 1, 0, len(ep) - 1)  # the command held at tj
            effort = ep.action[step].astype(np.float64) * float(morphology.motor["max_torque"])
            for k, t in enumerate(tj.tolist()):
                messages.append((t, "/joint_states", T["sensor_msgs/msg/JointState"](
                    header=header(t), name=names, position=q[k], velocity=qd[k],
                    effort=np.zeros(0) if command_topic else effort[k])))
            ti = clock(start, end, imu_hz)
            pitch, rate = _upsample(t_steps, phys["pitch"], ti), _upsample(t_steps, phys["pitch_velocity"], ti)
            for k, t in enumerate(ti.tolist()):
                messages.append((t, "/imu", T["sensor_msgs/msg/Imu"](
                    header=header(t), orientation=Q(x=0.0, y=float(np.sin(pitch[k] / 2)), z=0.0, w=float(np.cos(pitch[k] / 2))),
                    orientation_covariance=zeros9, angular_velocity=V3(x=0.0, y=float(rate[k]), z=0.0),
                    angular_velocity_covariance=zeros9, linear_acceleration=V3(x=0.0, y=0.0, z=9.81),
                    linear_acceleration_covariance=zeros9)))
            to = clock(start, end, odom_hz or 1.0 / CONTROL_DT)
            odom = _upsample(t_steps, np.stack([phys["height"], phys["x_velocity"], phys["z_velocity"]], axis=1), to)
            for k, t in enumerate(to.tolist()):
                pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=float(odom[k, 0])),
                                                   orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0))
                twist = T["geometry_msgs/msg/Twist"](linear=V3(x=float(odom[k, 1]), y=0.0, z=float(odom[k, 2])), angular=V3(x=0.0, y=0.0, z=0.0))
                messages.append((t, "/odom", T["nav_msgs/msg/Odometry"](
                    header=header(t), child_frame_id="torso",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov36),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov36))))
            for k, t in enumerate(t_steps[:-1].tolist()):
                stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
                if command_topic:
                    messages.append((t, "/motor_command", T[COMMAND_MSG](stamp=stamp, name=names, command=ep.action[k].astype(np.float64))))
                messages.append((t, "/reward", T["std_msgs/msg/Float64"](data=float(ep.reward[k]))))
            messages.sort(key=lambda m: m[0])
            for t, topic, msg in messages:
                bag.write(conns[topic], t, bytes(ts.serialize_cdr(msg, conns[topic].msgtype)))
            start = end + int(EPISODE_GAP_S * 1e9)
    return path


def table(morphology: Morphology, episodes: Sequence[Episode], with_time: bool = True) -> pa.Table:
    """One row per state: episode, t (s, from each episode's start), global state (SI),
    q_<joint> (deg), dq_<joint> (deg/s), a_<joint>, reward (the last row of an episode has
    the action and reward 0: no step follows it)."""
    cols: dict[str, list[np.ndarray]] = {}
    for k, ep in enumerate(episodes):
        phys = physical(ep, morphology)
        rows = len(ep) + 1
        part = {"episode": np.full(rows, k, dtype=np.int64)}
        if with_time:
            part["t"] = np.arange(rows) * CONTROL_DT
        part |= {key: phys[key] for key in ("height", "x_velocity", "pitch", "pitch_velocity", "z_velocity")}
        for j, node in enumerate(morphology.graph.nodes):
            part[f"q_{joint_name(node)}"] = np.degrees(phys["q"][:, j])
            part[f"dq_{joint_name(node)}"] = np.degrees(phys["qd"][:, j])
            part[f"a_{joint_name(node)}"] = np.append(ep.action[:, j].astype(np.float64), 0.0)
        part["reward"] = np.append(ep.reward.astype(np.float64), 0.0)
        for key, v in part.items():
            cols.setdefault(key, []).append(v)
    return pa.table({key: np.concatenate(v) for key, v in cols.items()})


def write_csv(path: str | Path, morphology: Morphology, episodes: Sequence[Episode]) -> Path:
    """The table of `table()` as CSV (with a time column)."""
    pacsv.write_csv(table(morphology, episodes), str(path))
    return Path(path)


def write_parquet(path: str | Path, morphology: Morphology, episodes: Sequence[Episode]) -> Path:
    """The table of `table()` as Parquet, without a time column (rows are control steps)."""
    pq.write_table(table(morphology, episodes, with_time=False), str(path), write_page_checksum=True)
    return Path(path)


def write_d4rl(path: str | Path, episodes: Sequence[Episode]) -> Path:
    """D4RL layout: observations [rows, 5+2N] (sgmorph observation units), actions, rewards,
    terminals, timeouts; T+1 rows per episode, the flag on its final state's row."""
    obs, act, rew, term, tout = [], [], [], [], []
    for ep in episodes:
        g, n = states(ep)
        obs.append(np.concatenate([g, n.reshape(len(n), -1)], axis=1))
        act.append(np.concatenate([ep.action, np.zeros((1, ep.action.shape[1]))]))
        rew.append(np.append(ep.reward, 0.0))
        ended = bool(ep.terminated[-1])
        term.append(np.append(np.zeros(len(ep), bool), ended))
        tout.append(np.append(np.zeros(len(ep), bool), not ended))
    with h5py.File(path, "w") as f:
        for key, parts, dtype in (("observations", obs, "f4"), ("actions", act, "f4"), ("rewards", rew, "f4"),
                                  ("terminals", term, "bool"), ("timeouts", tout, "bool")):
            f.create_dataset(key, data=np.concatenate(parts).astype(dtype))
    return Path(path)


def write_minari(path: str | Path, episodes: Sequence[Episode]) -> Path:
    """Minari layout: a group episode_<k> per episode with observations [T+1, 5+2N],
    actions [T, N], rewards, terminations, truncations [T]."""
    with h5py.File(path, "w") as f:
        for k, ep in enumerate(episodes):
            g, n = states(ep)
            grp = f.create_group(f"episode_{k}")
            grp.create_dataset("observations", data=np.concatenate([g, n.reshape(len(n), -1)], axis=1).astype("f4"))
            grp.create_dataset("actions", data=ep.action.astype("f4"))
            grp.create_dataset("rewards", data=ep.reward.astype("f4"))
            grp.create_dataset("terminations", data=ep.terminated.astype(bool))
            grp.create_dataset("truncations", data=ep.truncated.astype(bool))
    return Path(path)
