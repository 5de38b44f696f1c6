"""Import as labs record: duplicates by content, position targets through a
PD law, joint angles outside the motor range, the time source in errors, the joints that
`envs` lists, and the worked examples of docs/importing.md."""

from __future__ import annotations

import json
import random
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from typer.testing import CliRunner

from sgmorph.ingest import export, import_recording
from sgmorph.ingest.assemble import pd_torque
from sgmorph.ingest.importer import content_hashes
from sgmorph.morphology import get_morphology
from sgmorph.samples import DESIGN, simulate
from sgmorph.store import Store
from sgmorph_cli.app import app

ROOT = Path(__file__).resolve().parent.parent
DATASETS, DOC = ROOT / "datasets", ROOT / "docs" / "importing.md"
HC3B = get_morphology("halfcheetah", "hc3b")
HC2 = get_morphology("halfcheetah", "hc2")


@pytest.fixture(scope="module")
def episodes() -> list:  # type: ignore[type-arg]
    return simulate(HC3B, DESIGN, episodes=2, steps=30, seed=5)


def cli(*args: str, code: int = 0) -> str:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == code, result.output
    return result.output


def one_line_error(*args: str) -> str:
    out = cli(*args, code=1)
    lines = [line for line in out.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in out, out
    return lines[0]


def doc_example(name: str) -> tuple[str, list[str]]:
    """The YAML mapping after `<!-- example: name -->` in docs/importing.md, and the console
    commands that follow it."""
    text = DOC.read_text()
    yaml = re.search(rf"<!-- example: {name} -->\n```yaml\n(.*?)```", text, re.S)
    assert yaml is not None, name
    console = re.search(r"```console\n(.*?)```", text[yaml.end():], re.S)
    assert console is not None
    return yaml.group(1), console.group(1).splitlines()


# -- duplicates: the content hash covers the recorded data only ----------------------------------


def test_a_renamed_copy_is_refused_as_a_duplicate(episodes: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    path = export.write_csv(tmp_path / "run.csv", HC3B, episodes)
    store = tmp_path / "store"
    cli("import", str(path), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(store))
    copy = tmp_path / "elsewhere" / "renamed-run.csv"
    copy.parent.mkdir()
    shutil.copy(path, copy)
    line = one_line_error("import", str(copy), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(store))
    assert f"{copy}: already imported (2 episodes" in line
    cli("import", str(copy), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(store), "--force")
    assert len(Store(store).query("SELECT * FROM episodes")) == 4


@pytest.mark.parametrize("storage, suffix", [("mcap", ".mcap"), ("sqlite3", ".db3")])
def test_the_storage_file_of_an_imported_bag_folder_is_refused(episodes: list, tmp_path: Path, storage: str,  # type: ignore[type-arg]
                                                               suffix: str) -> None:
    mapping = tmp_path / "rosbag.mapping.yaml"
    shutil.copy(DATASETS / "rosbag.mapping.yaml", mapping)
    shutil.copy(DATASETS / "MotorCommand.msg", tmp_path / "MotorCommand.msg")
    bag = export.write_rosbag(tmp_path / "bag", HC3B, episodes, storage)
    store = Store(tmp_path / "store")
    report = import_recording(bag, mapping, store)
    (inner,) = [p for p in bag.iterdir() if p.suffix == suffix]
    assert report.content_hash == import_recording(inner, mapping, None, dry_run=True).content_hash
    line = one_line_error("import", str(inner), "--mapping", str(mapping), "--store", str(store.root))
    assert f"{inner}: already imported (2 episodes" in line
    renamed = tmp_path / "bag-copy"
    shutil.copytree(bag, renamed)
    assert "already imported" in one_line_error("import", str(renamed), "--mapping", str(mapping), "--store", str(store.root))


def test_a_recording_that_shares_a_file_with_an_import_is_refused(episodes: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    folder = tmp_path / "logs"
    folder.mkdir()
    export.write_csv(folder / "a.csv", HC3B, episodes[:1])
    export.write_csv(folder / "b.csv", HC3B, episodes[1:])
    store = tmp_path / "store"
    cli("import", str(folder), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(store))
    line = one_line_error("import", str(folder / "b.csv"), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(store))
    assert "already imported (2 episodes" in line  # the folder's two episodes share b.csv's data


@settings(max_examples=25, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=64), min_size=1, max_size=4, unique=True), st.randoms())
def test_the_content_hash_of_a_folder_does_not_depend_on_names(contents: list[bytes], rnd: random.Random) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        a, b = Path(tmp) / "a", Path(tmp) / "b"
        a.mkdir(), b.mkdir()
        names = [f"{k}.csv" for k in range(len(contents))]
        for name, data in zip(names, contents):
            (a / name).write_bytes(data)
        rnd.shuffle(names)
        for name, data in zip(names, contents):
            (b / f"renamed-{name}").write_bytes(data)
        assert content_hashes(a, "csv") == content_hashes(b, "csv")
        (b / "renamed-0.csv").write_bytes(b"x" * 65)  # longer than any of the contents
        assert content_hashes(a, "csv")[0] != content_hashes(b, "csv")[0]


# -- position targets: the PD law -----------------------------------------------------------------

POSITION_MAPPING = """mapping_version: 1
robot: {env: halfcheetah, morphology: hc2, design: [0.4, 0.4]}
global:
  height: {field: height, unit: m, relative_to_start: true}
  x_velocity: {field: vx, unit: m/s}
  pitch: {field: pitch, unit: rad}
  pitch_velocity: {field: pitch_rate, unit: rad/s}
  z_velocity: {field: vz, unit: m/s}
joints: {position: "q_{joint}", velocity: "dq_{joint}", unit: rad, nodes: {bthigh: b, fthigh: f}}
action: {kind: position, kp: 20.0, kd: 0.5, field: "target_{joint}", nodes: {bthigh: b, fthigh: f}}
reward: {compute: locomotion}
"""


def test_position_targets_become_the_torques_of_the_pd_law(tmp_path: Path) -> None:
    """Five rows (four steps) of a 2-joint robot, its torques worked out by hand:
    τ = 20 (q* − q) − 0.5 q̇ N·m, a = clip(τ / 65, −1, 1) (halfcheetah: 65 N·m)."""
    rows = {
        "height": [0.6] * 5, "vx": [0.5] * 5, "pitch": [0.0] * 5, "pitch_rate": [0.0] * 5, "vz": [0.0] * 5,
        "q_b": [0.1, 0.2, -0.1, 0.3, 0.0], "dq_b": [2.0, -1.0, 0.0, 4.0, 0.0], "target_b": [0.3, 0.2, 0.5, -0.4, 0.0],
        "q_f": [0.0] * 5, "dq_f": [0.0] * 5, "target_f": [4.0, -4.0, 1.0, 0.0, 0.0],
    }
    pacsv.write_csv(pa.table(rows), str(tmp_path / "targets.csv"))
    (tmp_path / "m.yaml").write_text(POSITION_MAPPING)
    store = Store(tmp_path / "store")
    import_recording(tmp_path / "targets.csv", tmp_path / "m.yaml", store)
    by_hand = [  # bthigh: 20·0.2 − 0.5·2 = 3; 20·0 + 0.5 = 0.5; 20·0.6 = 12; 20·(−0.7) − 0.5·4 = −16 (N·m)
        [3 / 65, 80 / 65], [0.5 / 65, -80 / 65], [12 / 65, 20 / 65], [-16 / 65, 0.0],
    ]  # fthigh: 20·4 = 80 and −80 saturate at ±1; 20·1 = 20; 0
    want = np.clip(np.array(by_hand), -1.0, 1.0)
    np.testing.assert_allclose(store.load_transitions("halfcheetah", "hc2").action.numpy(), want, atol=1e-6)
    np.testing.assert_allclose(pd_torque(np.array(0.3), np.array(0.1), np.array(2.0), 20.0, 0.5), 3.0)


def test_position_targets_recover_the_commands_they_were_made_from(episodes: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    """The worked CSV example of docs/importing.md: targets written by inverting the PD law
    of the simulated commands import as those commands, and its dry run prints as shown."""
    yaml, console = doc_example("position-csv")
    kp, kd = 20.0, 0.5
    table = export.table(HC3B, episodes)
    for j, node in enumerate(HC3B.graph.nodes):
        q, qd = (np.radians(table.column(f"{c}_{export.joint_name(node)}").to_numpy()) for c in ("q", "dq"))
        a = table.column(f"a_{export.joint_name(node)}").to_numpy()
        target = q + (a * float(HC3B.motor["max_torque"]) + kd * qd) / kp  # kp (q* − q) − kd q̇ = a · max_torque
        table = table.append_column(f"target_{export.joint_name(node)}", pa.array(np.degrees(target)))
    pacsv.write_csv(table, str(tmp_path / "targets.csv"))
    (tmp_path / "targets.mapping.yaml").write_text(yaml)
    (command,) = [line[2:] for line in console if line.startswith("$ ")]
    args = shlex.split(command)
    assert args[:2] == ["sgmorph", "import"]
    args = [str(tmp_path / a) if a.endswith((".csv", ".yaml")) else a for a in args[1:]]
    out = cli(*args)
    assert out.startswith(f"would import 2 episodes, {sum(len(e) for e in episodes)} steps")
    store = Store(tmp_path / "store")
    import_recording(tmp_path / "targets.csv", tmp_path / "targets.mapping.yaml", store)
    want = np.concatenate([e.action for e in episodes])
    np.testing.assert_allclose(store.load_transitions("halfcheetah", "hc3b").action.numpy(), want, atol=1e-5)


def test_position_targets_need_a_gain(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text(POSITION_MAPPING.replace("kp: 20.0, ", ""))
    line = one_line_error("import", str(DATASETS / "hc3b-run.csv"), "--mapping", str(tmp_path / "m.yaml"),
                          "--store", str(tmp_path / "s"))
    assert "m.yaml" in line and "'kp' is a required property" in line


# -- joint angles outside the motor range ---------------------------------------------------------


def test_joint_angles_outside_the_motor_range_are_refused_with_their_count(episodes: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    table = export.table(HC3B, episodes)
    column = "q_bshin_joint"
    values = table.column(column).to_numpy().copy()
    r = np.degrees(float(HC3B.motor["range"]))
    values[[3, 4, 40]] = [1.75 * r, 1.2 * r, -2.5 * r]  # rows 3, 4 of episode 0; row 9 of episode 1
    path = tmp_path / "far.csv"
    pacsv.write_csv(table.set_column(table.column_names.index(column), column, [values]), str(path))
    line = one_line_error("import", str(path), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(tmp_path / "s"))
    assert "episode 0: joint angles outside the motor range (±0.6 rad from the rest pose): bshin in 2 of 31 rows" in line
    assert "worst: bshin at row 3 (t=0.050 s), 1.05 rad (1.75 of the range)" in line
    assert "joints.allow_out_of_range" in line and not (tmp_path / "s").exists()

    allowing = tmp_path / "allow.yaml"
    allowing.write_text((DATASETS / "csv.mapping.yaml").read_text().replace("  unit: deg ", "  allow_out_of_range: true\n  unit: deg "))
    report = import_recording(path, allowing, Store(tmp_path / "s"))
    assert report.fields["bshin.position"]["min"] == pytest.approx(-2.5, abs=1e-5)
    assert report.fields["bshin.position"]["max"] == pytest.approx(1.75, abs=1e-5)


def test_joint_angles_in_observation_units_are_checked_too(tmp_path: Path) -> None:
    text = (DATASETS / "d4rl.mapping.yaml").read_text()
    path = tmp_path / "far.h5"
    shutil.copy(DATASETS / "hc3b-run.d4rl.h5", path)
    with h5py.File(path, "r+") as f:
        obs = f["observations"][...]
        obs[7, 5] = -2.5  # node 0's position: the first after the 5 global values
        f["observations"][...] = obs
    (tmp_path / "m.yaml").write_text(text)
    line = one_line_error("import", str(path), "--mapping", str(tmp_path / "m.yaml"), "--store", str(tmp_path / "s"))
    assert "bthigh in 1 of" in line and "-2.5 of the range" in line


# -- the time source in errors --------------------------------------------------------------------


def test_time_going_backwards_names_the_time_column(episodes: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    table = export.table(HC3B, episodes)
    t = table.column("t").to_numpy().copy()
    t[45] = 0.01
    path = tmp_path / "back.csv"
    pacsv.write_csv(table.set_column(table.column_names.index("t"), "t", [t]), str(path))
    line = one_line_error("import", str(path), "--mapping", str(DATASETS / "csv.mapping.yaml"), "--store", str(tmp_path / "s"))
    assert "episode 1, row 45" in line and "time column 't': timestamp goes backwards" in line
    assert "height" not in line and "global." not in line


def test_header_stamps_going_backwards_name_the_topic_and_time_source(episodes: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    src = export.write_rosbag(tmp_path / "bag", HC3B, episodes, "mcap")
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(export.COMMAND_DEF, export.COMMAND_MSG))
    seen = 0
    with Reader(src) as reader, Writer(tmp_path / "back", version=9) as out:
        conns = {c.id: out.add_connection(c.topic, c.msgtype, typestore=ts) for c in reader.connections}
        for conn, t, raw in reader.messages():
            if conn.topic == "/imu":
                seen += 1
                if seen == 20:
                    msg = ts.deserialize_cdr(raw, conn.msgtype)
                    msg.header.stamp.sec -= 1
                    raw = ts.serialize_cdr(msg, conn.msgtype)
            out.write(conns[conn.id], t, raw)
    mapping = tmp_path / "m.yaml"
    mapping.write_text((DATASETS / "rosbag.mapping.yaml").read_text().replace("time: {source: bag}", "time: {source: header}"))
    shutil.copy(DATASETS / "MotorCommand.msg", tmp_path / "MotorCommand.msg")
    line = one_line_error("import", str(tmp_path / "back"), "--mapping", str(mapping), "--store", str(tmp_path / "s"))
    assert "topic /imu header.stamp (time.source: header): timestamp goes backwards" in line


# -- what a mapping needs to know: envs lists each node's joint ------------------------------------


def test_envs_lists_each_nodes_joint(tmp_path: Path) -> None:
    (family,) = json.loads(cli("envs", "--env", "halfcheetah", "--json", "--store", str(tmp_path / "none")))
    hc2 = next(m for m in family["morphologies"] if m["id"] == "hc2")
    assert hc2["joints"][0] == {"name": "bthigh", "parent": "torso", "mount": -1.0, "lateral": 0.0, "rest_angle": 0.45,
                                "range": [-0.6, 0.6], "range_from_straight": [pytest.approx(-0.15), pytest.approx(1.05)],
                                "max_torque": 65.0, "stiffness": 180.0, "damping": 4.5}
    table = cli("envs", "--env", "halfcheetah", "--detail", "--store", str(tmp_path / "none"))
    assert "hc2: joints" in table and "max" in table and "spring" in table and "damping" in table
    row = next(line for line in table.splitlines() if "fthigh" in line and "torso" in line and "±0.6" in line)
    assert "-0.45" in row and "65" in row and "180" in row and "4.5" in row


# -- the worked example of a bag without a command topic ------------------------------------------


def test_the_bag_without_a_command_topic_example_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    yaml, console = doc_example("effort-bag")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "effort.mapping.yaml").write_text(yaml)
    commands = [line[2:] for line in console if line.startswith("$ ")]
    expected = [line for line in console if line and not line.startswith("$ ")]
    python, sgmorph = commands
    subprocess.run([sys.executable, *shlex.split(python)[1:]], check=True, cwd=tmp_path)
    with Reader(tmp_path / "effort-bag") as bag:
        assert sorted(c.topic for c in bag.connections) == ["/imu", "/joint_states", "/odom", "/reward"]
    out = cli(*shlex.split(sgmorph)[1:], "--store", str(tmp_path / "s"))
    assert " ".join(out.split()).startswith(" ".join(expected[0].split()))  # the console wraps long lines
