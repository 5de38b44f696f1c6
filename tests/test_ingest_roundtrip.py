"""Simulated episodes exported to each format and imported back give the same steps."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from sgmorph.ingest import export, import_recording, load_mapping, read_episodes
from sgmorph.ingest.assemble import quaternion_pitch
from sgmorph.ingest.cdr import decode_fields, decode_fields_slow
from sgmorph.samples import DESIGN, simulate
from sgmorph.morphology import get_morphology
from sgmorph.morphology.task import LINEAR_VELOCITY_SCALE
from sgmorph.morphology.task import FALL_REWARD, locomotion_reward
from sgmorph.store import Episode, Store

DATASETS = Path(__file__).resolve().parent.parent / "datasets"
FIELDS = ("obs_global", "obs_nodes", "action", "reward", "next_obs_global", "next_obs_nodes")
RATE = 1.0 / export.CONTROL_DT


@pytest.fixture(scope="module")
def robot():  # type: ignore[no-untyped-def]
    morphology = get_morphology("halfcheetah", "hc3b")
    return morphology, simulate(morphology, DESIGN, episodes=2, steps=40, seed=3)


def rewrite_bag(src: Path, dst: Path, change: Callable[[Any, int, bytes, Any], tuple[int, bytes]]) -> None:
    """Copy the bag `src` to `dst`, each message as change(connection, time, raw, typestore) returns it."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(export.COMMAND_DEF, export.COMMAND_MSG))
    with Reader(src) as reader, Writer(dst, version=9) as out:
        conns = {c.id: out.add_connection(c.topic, c.msgtype, typestore=ts) for c in reader.connections}
        for conn, t, raw in reader.messages():
            t, raw = change(conn, t, raw, ts)
            out.write(conns[conn.id], t, raw)


def assert_same(got: list, want: list, atol: float = 1e-5) -> None:  # type: ignore[type-arg]
    assert [len(e) for e in got] == [len(e) for e in want]
    for a, b in zip(got, want):
        for name in FIELDS:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, err_msg=name)
        np.testing.assert_array_equal(a.terminated, b.terminated)
        np.testing.assert_array_equal(a.truncated, b.truncated)


WRITERS = {
    "db3": (lambda p, m, e: export.write_rosbag(p, m, e, "sqlite3", joint_hz=4 * RATE, imu_hz=3 * RATE), "bag", "rosbag"),
    "mcap": (lambda p, m, e: export.write_rosbag(p, m, e, "mcap", joint_hz=4 * RATE, imu_hz=3 * RATE), "bag", "rosbag"),
    "csv": (export.write_csv, "run.csv", "csv"),
    "parquet": (export.write_parquet, "run.parquet", "parquet"),
    "d4rl": (lambda p, m, e: export.write_d4rl(p, e), "run.h5", "d4rl"),
    "minari": (lambda p, m, e: export.write_minari(p, e), "run.h5", "minari"),
}


@pytest.mark.parametrize("kind", list(WRITERS))
def test_round_trip_through_the_store(kind: str, robot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    morphology, episodes = robot
    write, name, mapping = WRITERS[kind]
    path = write(tmp_path / name, morphology, episodes)
    store = Store(tmp_path / "store")
    report = import_recording(path, DATASETS / f"{mapping}.mapping.yaml", store)
    assert (report.episodes, report.steps) == (2, sum(len(e) for e in episodes))
    t = store.load_transitions("halfcheetah", "hc3b", source="lab")
    want = np.concatenate([e.obs_global for e in episodes])
    np.testing.assert_allclose(t.obs_global.numpy(), want, atol=1e-5)
    np.testing.assert_allclose(t.action.numpy(), np.concatenate([e.action for e in episodes]), atol=1e-6)
    got, _ = read_episodes(path, report.format, load_mapping(DATASETS / f"{mapping}.mapping.yaml"), morphology)
    assert_same(got, episodes)


def test_shipped_samples_import(tmp_path: Path) -> None:
    for sample, mapping in (("hc3b-run.db3-bag", "rosbag"), ("hc3b-run.mcap-bag", "rosbag"), ("hc3b-run.csv", "csv"),
                            ("hc3b-run.parquet", "parquet"), ("hc3b-run.d4rl.h5", "d4rl"), ("hc3b-run.minari.h5", "minari")):
        report = import_recording(DATASETS / sample, DATASETS / f"{mapping}.mapping.yaml", None, dry_run=True)
        assert report.episodes == 2 and report.steps == 160, sample


def test_sensor_rates_that_do_not_divide_the_control_rate(robot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """JointState at 500 Hz and Imu at 200 Hz: resampling to 60.6 Hz is close, not exact."""
    morphology, episodes = robot
    path = export.write_rosbag(tmp_path / "bag", morphology, episodes, "mcap", joint_hz=500, imu_hz=200, odom_hz=100)
    got, _ = read_episodes(path, "mcap", load_mapping(DATASETS / "rosbag.mapping.yaml"), morphology)
    assert abs(len(got[0]) - len(episodes[0])) <= 1
    n = min(len(got[0]), len(episodes[0]))
    np.testing.assert_allclose(got[0].obs_nodes[:n], episodes[0].obs_nodes[:n], atol=0.05)
    np.testing.assert_allclose(got[0].action[:n], episodes[0].action[:n], atol=1e-6)


def test_computed_reward_and_termination(robot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    morphology, episodes = robot
    path = export.write_csv(tmp_path / "run.csv", morphology, episodes)
    text = (DATASETS / "csv.mapping.yaml").read_text().replace("reward: {field: reward}", "reward: {compute: locomotion}")
    text += "terminated: {compute: pitch}\n"
    (tmp_path / "m.yaml").write_text(text)
    got, _ = read_episodes(path, "csv", load_mapping(tmp_path / "m.yaml"), morphology)
    for ep in got:
        vx = ep.next_obs_global[:, 1] / LINEAR_VELOCITY_SCALE
        want = np.where(ep.terminated, FALL_REWARD, [locomotion_reward(v) for v in vx])
        np.testing.assert_allclose(ep.reward, want, atol=1e-6)
        np.testing.assert_array_equal(ep.terminated, np.abs(ep.next_obs_global[:, 2]) > 1.25)


def test_falls_end_the_episode(robot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    morphology, episodes = robot
    ep = episodes[0]
    tipped = Episode(**{**ep.__dict__, "next_obs_global": ep.next_obs_global.copy(), "obs_global": ep.obs_global.copy()})
    tipped.next_obs_global[9, 2] = tipped.obs_global[10, 2] = 1.4  # the state after step 9 is a fall
    path = export.write_parquet(tmp_path / "run.parquet", morphology, [tipped])
    text = (DATASETS / "parquet.mapping.yaml").read_text() + "terminated: {compute: pitch}\n"
    (tmp_path / "m.yaml").write_text(text)
    (got,), _ = read_episodes(path, "parquet", load_mapping(tmp_path / "m.yaml"), morphology)
    assert len(got) == 10 and got.terminated[-1] and not got.truncated[-1] and not got.terminated[:-1].any()


@settings(max_examples=25, deadline=None)
@given(st.floats(-1.5, 1.5), st.sampled_from(["xyzw", "wxyz"]), st.floats(0.5, 2.0))
def test_quaternion_pitch(pitch: float, order: str, norm: float) -> None:
    q = {"x": 0.0, "y": np.sin(pitch / 2) * norm, "z": 0.0, "w": np.cos(pitch / 2) * norm}
    assert quaternion_pitch(np.array([[q[c] for c in order]]), order)[0] == pytest.approx(pitch, abs=1e-9)


JOINT_NAMES = st.lists(st.text("abcxyz_", min_size=1, max_size=12), min_size=1, max_size=7, unique=True)


@settings(max_examples=30, deadline=None)
@given(JOINT_NAMES, st.text("abc/", max_size=9), st.integers(1, 6), st.integers(0, 2**31 - 1), st.booleans())
def test_vectorised_cdr_decoding_matches_rosbags(names: list[str], frame: str, n: int, seed: int, effort: bool) -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(seed)
    raws = [bytes(ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=i), frame_id=frame * (i % 2)),
        name=names, position=rng.normal(size=len(names)), velocity=np.zeros(0),
        effort=rng.normal(size=len(names)) if effort else np.zeros(0)), "sensor_msgs/msg/JointState")) for i in range(n)]
    paths = {"position", "effort", "header.stamp.nanosec"}
    fast = decode_fields(ts, "sensor_msgs/msg/JointState", raws, paths | {"name"})
    slow = decode_fields_slow(ts, "sensor_msgs/msg/JointState", raws, paths)
    assert fast["name"] == tuple(names)
    for p in paths:
        np.testing.assert_array_equal(fast[p].reshape(n, -1), np.array([np.atleast_1d(r[p]) for r in slow]).reshape(n, -1))


def test_joints_matched_by_name_when_message_order_changes(robot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A driver that publishes joints in a different order per message (falls back to per-message decoding)."""
    morphology, episodes = robot
    src = export.write_rosbag(tmp_path / "src", morphology, episodes[:1], "sqlite3", joint_hz=2 * RATE, imu_hz=RATE)
    rng = np.random.default_rng(0)

    def shuffle(conn: Any, t: int, raw: bytes, ts: Any) -> tuple[int, bytes]:
        if conn.topic == "/joint_states":
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            order = rng.permutation(len(msg.name))
            msg.name = [msg.name[i] for i in order]
            msg.position, msg.velocity = msg.position[order], msg.velocity[order]
            raw = bytes(ts.serialize_cdr(msg, conn.msgtype))
        return t, raw

    rewrite_bag(src, tmp_path / "shuffled", shuffle)
    got, _ = read_episodes(tmp_path / "shuffled", "rosbag2", load_mapping(DATASETS / "rosbag.mapping.yaml"), morphology)
    assert_same(got, episodes[:1])


def test_header_stamps_instead_of_receive_times(robot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Receive times lag the sensors by a random latency; time.source header undoes it."""
    morphology, episodes = robot
    src = export.write_rosbag(tmp_path / "src", morphology, episodes[:1], "sqlite3", joint_hz=4 * RATE, imu_hz=3 * RATE)
    rng = np.random.default_rng(1)

    def delay(conn: Any, t: int, raw: bytes, ts: Any) -> tuple[int, bytes]:
        return t + (int(rng.uniform(0.2e6, 1.5e6)) if conn.topic in ("/joint_states", "/imu", "/odom") else 0), raw

    rewrite_bag(src, tmp_path / "late", delay)
    text = (DATASETS / "rosbag.mapping.yaml").read_text()
    (tmp_path / "MotorCommand.msg").write_text(export.COMMAND_DEF)
    for source in ("header", "bag"):
        (tmp_path / f"{source}.yaml").write_text(text.replace("time: {source: bag}", f"time: {{source: {source}}}"))
    got, _ = read_episodes(tmp_path / "late", "rosbag2", load_mapping(tmp_path / "header.yaml"), morphology)
    assert_same(got, episodes[:1])
    late, _ = read_episodes(tmp_path / "late", "rosbag2", load_mapping(tmp_path / "bag.yaml"), morphology)
    n = min(len(late[0]), len(episodes[0]))
    assert np.max(np.abs(late[0].obs_nodes[:n] - episodes[0].obs_nodes[:n])) > 1e-4
