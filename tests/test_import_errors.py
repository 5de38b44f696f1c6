"""Each category of bad input gives one clear line, exit 1 and an unchanged store."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pyarrow.csv as pacsv
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from typer.testing import CliRunner

from sgmorph.ingest import export
from sgmorph.morphology import get_morphology
from sgmorph.store import Episode
from sgmorph_cli.app import app

DATASETS = Path(__file__).resolve().parent.parent / "datasets"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store that already holds one import (so 'unchanged' is checked on a real store)."""
    root = tmp_path_factory.mktemp("store") / "store"
    result = CliRunner().invoke(app, ["import", str(DATASETS / "hc3b-run.parquet"), "--mapping",
                                      str(DATASETS / "parquet.mapping.yaml"), "--store", str(root)])
    assert result.exit_code == 0, result.output
    return root


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def fails(store: Path, path: Path, mapping: Path, *extra: str) -> str:
    """Run the import; assert exit 1, one line, no traceback, store unchanged; return the line."""
    before = snapshot(store)
    result = CliRunner().invoke(app, ["import", str(path), "--mapping", str(mapping), "--store", str(store), *extra])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    assert snapshot(store) == before
    return lines[0]


def edited_csv(tmp_path: Path, column: str, row: int, value: float) -> Path:
    table = pacsv.read_csv(DATASETS / "hc3b-run.csv")
    values = table.column(column).to_numpy().astype(np.float64)
    values[row] = value
    path = tmp_path / "bad.csv"
    pacsv.write_csv(table.set_column(table.column_names.index(column), column, [values]), str(path))
    return path


def edited_cell(tmp_path: Path, column: str, row: int, text: str) -> Path:
    """hc3b-run.csv with the cell of `column` in data row `row` (file line row + 2) replaced by `text`."""
    lines = (DATASETS / "hc3b-run.csv").read_text().splitlines()
    cells = lines[row + 1].split(",")
    cells[lines[0].replace('"', "").split(",").index(column)] = text
    lines[row + 1] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def edited_mapping(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (DATASETS / name).read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    shutil.copy(DATASETS / "MotorCommand.msg", tmp_path / "MotorCommand.msg")
    return path


def test_missing_joint(store: Path, tmp_path: Path) -> None:
    mapping = edited_mapping(tmp_path, "rosbag.mapping.yaml", "nodes: {bthigh: bthigh_joint,", "nodes: {bthigh: hip_joint,")
    line = fails(store, DATASETS / "hc3b-run.db3-bag", mapping)
    assert "hc3b-run.db3-bag" in line and "joint 'hip_joint'" in line and "joints.nodes.bthigh" in line and "missing" in line


def test_unknown_joint_in_the_recording(store: Path, tmp_path: Path) -> None:
    hc4 = get_morphology("halfcheetah", "hc4")
    zeros = lambda *s: np.zeros(s, np.float32)  # noqa: E731
    ep = Episode(zeros(20, 5), zeros(20, 4, 2), zeros(20, 4), zeros(20), zeros(20, 5), zeros(20, 4, 2),
                 np.zeros(20, bool), np.eye(20, dtype=bool)[-1])
    bag = export.write_rosbag(tmp_path / "hc4-bag", hc4, [ep], "mcap", joint_hz=100, imu_hz=100)
    line = fails(store, bag, DATASETS / "rosbag.mapping.yaml")
    assert "hc4-bag" in line and "/joint_states" in line and "unknown joint 'fshin_joint'" in line and "joints.ignore" in line


def test_unknown_node_in_the_mapping(store: Path, tmp_path: Path) -> None:
    mapping = edited_mapping(tmp_path, "csv.mapping.yaml", "fthigh: fthigh_joint}\naction", "fthigh: fthigh_joint, tail: tail_joint}\naction")
    line = fails(store, DATASETS / "hc3b-run.csv", mapping)
    assert "unknown node 'tail'" in line and "hc3b" in line


@pytest.mark.parametrize("value, word", [(float("nan"), "NaN"), (float("inf"), "infinite")])
def test_nan_and_inf(store: Path, tmp_path: Path, value: float, word: str) -> None:
    line = fails(store, edited_csv(tmp_path, "q_bshin_joint", 17, value), DATASETS / "csv.mapping.yaml")
    assert "bad.csv" in line and "row 17" in line and "episode 0" in line and "q_bshin_joint" in line and word in line


def test_text_in_a_number_column(store: Path, tmp_path: Path) -> None:
    path = edited_cell(tmp_path, "q_bshin_joint", 17, "abc")
    line = fails(store, path, DATASETS / "csv.mapping.yaml")
    where = "episode 0, row 17 (t=0.281 s): column 'q_bshin_joint' (joints.nodes.bshin)"
    assert line == f"error: {path}: {where}: holds text 'abc', not a number"
    path = edited_cell(tmp_path, "t", 39, "x1")  # the time column: episodes are not known yet
    assert fails(store, path, DATASETS / "csv.mapping.yaml") == f"error: {path}: row 39: column 't' holds text 'x1', not a number"


def test_csv_row_with_too_few_cells(store: Path, tmp_path: Path) -> None:
    path = tmp_path / "short.csv"
    lines = (DATASETS / "hc3b-run.csv").read_text().splitlines()
    lines[18] = "0,0.1,2,3,4"
    path.write_text("\n".join(lines) + "\n")
    line = fails(store, path, DATASETS / "csv.mapping.yaml")
    assert line == f"error: {path}: line 19: 5 cells, but the header has 17 columns (truncated or corrupt?)"


def test_timestamps_going_backwards(store: Path, tmp_path: Path) -> None:
    line = fails(store, edited_csv(tmp_path, "t", 100, 0.1), DATASETS / "csv.mapping.yaml")
    assert "bad.csv" in line and "episode 1" in line and "row 100" in line and "backwards" in line


def test_value_outside_the_declared_range(store: Path, tmp_path: Path) -> None:
    line = fails(store, edited_csv(tmp_path, "pitch", 30, 5.0), DATASETS / "csv.mapping.yaml")
    assert "row 30" in line and "'pitch'" in line and "global.pitch" in line and "outside the declared range [-3.2, 3.2]" in line


def test_action_outside_its_range(store: Path, tmp_path: Path) -> None:
    line = fails(store, edited_csv(tmp_path, "a_fthigh_joint", 12, 1.7), DATASETS / "csv.mapping.yaml")
    assert "step 12" in line and "'fthigh'" in line and "outside [-1, 1]" in line


def test_dimensions_that_do_not_match_the_morphology(store: Path, tmp_path: Path) -> None:
    path = tmp_path / "narrow.h5"
    shutil.copy(DATASETS / "hc3b-run.d4rl.h5", path)
    with h5py.File(path, "a") as f:
        actions = f["actions"][()]
        del f["actions"]
        f["actions"] = actions[:, :2]
    line = fails(store, path, DATASETS / "d4rl.mapping.yaml")
    assert "narrow.h5" in line and "'actions' has 2 columns" in line
    line = fails(store, DATASETS / "hc3b-run.d4rl.h5", DATASETS / "d4rl.mapping.yaml", "--design", "0.4,0.4")
    assert "design has 2 values but this morphology needs 3" in line


def test_empty_topic(store: Path, tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    src = DATASETS / "hc3b-run.mcap-bag"
    ts.register(get_types_from_msg(export.COMMAND_DEF, export.COMMAND_MSG))
    with Reader(src) as reader, Writer(tmp_path / "no-imu", version=9, storage_plugin=StoragePlugin.MCAP) as out:
        conns = {c.id: out.add_connection(c.topic, c.msgtype, typestore=ts) for c in reader.connections}
        for conn, t, raw in reader.messages():
            if conn.topic != "/imu":
                out.write(conns[conn.id], t, raw)
    line = fails(store, tmp_path / "no-imu", DATASETS / "rosbag.mapping.yaml")
    assert "no-imu" in line and "topic '/imu' has no messages" in line


@pytest.mark.parametrize("sample, mapping", [("hc3b-run.mcap-bag", "rosbag"), ("hc3b-run.db3-bag", "rosbag"),
                                             ("hc3b-run.csv", "csv"), ("hc3b-run.parquet", "parquet"),
                                             ("hc3b-run.minari.h5", "minari")])
def test_truncated_files(store: Path, tmp_path: Path, sample: str, mapping: str) -> None:
    src = DATASETS / sample
    if src.is_dir():
        path = tmp_path / sample
        shutil.copytree(src, path)
        data = next(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
    else:
        path = data = tmp_path / sample
        shutil.copy(src, path)
    content = data.read_bytes()
    data.write_bytes(content[: len(content) * 2 // 3 + 7])
    line = fails(store, path, DATASETS / f"{mapping}.mapping.yaml")
    assert str(path.name) in line and ("truncated" in line or "corrupt" in line)


@pytest.mark.parametrize("name, mapping, extra", [
    ("nosuch.csv", "csv", ()), ("nosuch.h5", "d4rl", ()), ("nosuch.parquet", "parquet", ()),
    ("nosuch-bag", "rosbag", ("--format", "mcap")), ("nosuch-bag", "rosbag", ()),
])  # fmt: skip
def test_missing_recording(store: Path, tmp_path: Path, name: str, mapping: str, extra: tuple[str, ...]) -> None:
    path = tmp_path / name
    assert fails(store, path, DATASETS / f"{mapping}.mapping.yaml", *extra) == f"error: {path}: no such file or folder"


@pytest.mark.parametrize("sample, mapping, fmt, data, message", [
    ("hc3b-run.csv", "csv", "parquet", "", "not a Parquet file but a text (CSV) file"),
    ("hc3b-run.parquet", "parquet", "csv", "", "not a text (CSV) file but a Parquet file"),
    ("hc3b-run.d4rl.h5", "d4rl", "csv", "", "not a text (CSV) file but an HDF5 file"),
    ("hc3b-run.csv", "csv", "hdf5", "", "not an HDF5 file but a text (CSV) file"),
    ("hc3b-run.mcap-bag", "rosbag", "rosbag2", "/hc3b-run.mcap-bag.mcap", "not a ROS 2 .db3 (SQLite) file but an MCAP file"),
    ("hc3b-run.db3-bag", "rosbag", "mcap", "/hc3b-run.db3-bag.db3", "not an MCAP file but a ROS 2 .db3 (SQLite) file"),
])  # fmt: skip
def test_content_that_is_not_the_given_format(store: Path, sample: str, mapping: str, fmt: str, data: str, message: str) -> None:
    line = fails(store, DATASETS / sample, DATASETS / f"{mapping}.mapping.yaml", "--format", fmt)
    assert line == f"error: {DATASETS / sample}{data}: {message}; check --format"


def test_content_that_is_not_what_the_name_says(store: Path, tmp_path: Path) -> None:
    path = tmp_path / "run.parquet"
    shutil.copy(DATASETS / "hc3b-run.csv", path)
    line = fails(store, path, DATASETS / "csv.mapping.yaml")
    assert line == f"error: {path}: not a Parquet file but a text (CSV) file; check --format"


def test_bad_mapping_names_the_field(store: Path, tmp_path: Path) -> None:
    mapping = edited_mapping(tmp_path, "csv.mapping.yaml", "unit: deg ", "unit: grad ")
    line = fails(store, DATASETS / "hc3b-run.csv", mapping)
    assert "csv.mapping.yaml" in line and "joints/unit" in line


def test_same_file_twice_is_refused_unless_forced(store: Path) -> None:
    args = [str(DATASETS / "hc3b-run.parquet"), "--mapping", str(DATASETS / "parquet.mapping.yaml")]
    line = fails(store, *map(Path, args[::2]))
    assert "already imported" in line and "--force" in line
    result = CliRunner().invoke(app, ["import", *args, "--store", str(store), "--force", "--json"])
    assert result.exit_code == 0, result.output
    assert '"episodes": 2' in result.output


def test_a_mismatch_is_reported_before_already_imported(store: Path) -> None:
    # the store holds hc3b-run.parquet already (the fixture)
    line = fails(store, DATASETS / "hc3b-run.parquet", DATASETS / "parquet.mapping.yaml",
                 "--morphology", "hc4", "--design", "0.4,0.4,0.4,0.4")
    assert line == f"error: {DATASETS / 'parquet.mapping.yaml'}: joints.nodes: node 'fshin' of halfcheetah/hc4 is not mapped"


def test_dry_run_reports_and_writes_nothing(tmp_path: Path) -> None:
    root = tmp_path / "store"
    result = CliRunner().invoke(app, ["import", str(DATASETS / "hc3b-run.minari.h5"), "--mapping",
                                      str(DATASETS / "minari.mapping.yaml"), "--store", str(root), "--dry-run", "--json"])
    assert result.exit_code == 0, result.output
    assert not root.exists()
    report = json.loads(result.output)
    assert report["dry_run"] and report["episodes"] == 2 and report["steps"] == 160
    assert report["duration_s"] == pytest.approx(160 * export.CONTROL_DT)
    assert set(report["fields"]["bthigh.action"]) == {"min", "max", "mean"}
    assert -1 <= report["fields"]["bthigh.action"]["min"] <= report["fields"]["bthigh.action"]["max"] <= 1


def test_a_mapping_file_that_is_not_yaml_or_not_there(store: Path, tmp_path: Path) -> None:
    mapping = edited_mapping(tmp_path, "csv.mapping.yaml", "fthigh: fthigh_joint}", "fthigh: fthigh_joint")
    line = fails(store, DATASETS / "hc3b-run.csv", mapping)
    assert line.startswith(f"error: {mapping}: not valid JSON/YAML at line ") and ", column " in line
    missing = tmp_path / "none.yaml"
    assert fails(store, DATASETS / "hc3b-run.csv", missing).startswith(f"error: {missing}: cannot read mapping file:")
