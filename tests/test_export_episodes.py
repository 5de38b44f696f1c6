"""`sgmorph export-episodes`: stored episodes as a Minari dataset, read back by Minari, and as a
LeRobot v3.0 dataset, read by the format's documented layout with pyarrow (lerobot itself pulls
torchvision and datasets, whose wheels do not load with the set-up's CPU torch; docs/importing.md
says how LeRobot's reader was run on an export by hand); both round-trip through `sgmorph import`
to the same transitions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from sgmorph.morphology import get_morphology
from sgmorph.morphology.task import CONTROL_DT
from sgmorph.samples import simulate
from sgmorph.store import Store
from sgmorph.store.episode import simulated_timestamps
from sgmorph_cli.app import app
from tests.test_cli_sim import one_line_error

HC2 = get_morphology("halfcheetah", "hc2")
DESIGN = (0.45, 0.3)
FIELDS = ("obs_global", "obs_nodes", "action", "reward", "next_obs_global", "next_obs_nodes", "terminated", "truncated")


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    """Simulated hc2 episodes in two batches (one ends in a fall: a terminated episode), and
    episodes of two other robots that a dataset must leave out."""
    root = tmp_path_factory.mktemp("export") / "store"
    s = Store(root)
    s.write_episodes(HC2, DESIGN, simulate(HC2, DESIGN, 2, 30))
    s.write_episodes(HC2, DESIGN, simulate(HC2, DESIGN, 1, 45, seed=7))
    s.write_episodes(HC2, (0.3, 0.3), simulate(HC2, (0.3, 0.3), 1, 10))
    cr3 = get_morphology("crawler", "cr3")
    s.write_episodes(cr3, cr3.design_space.sample(seed=0), simulate(cr3, cr3.design_space.sample(seed=0), 1, 10))
    return s


ONE_ROBOT = "morphology = 'hc2' AND design[1] = 0.45"


def export(store: Store, fmt: str, out: Path, *extra: str) -> dict:
    result = invoke("export-episodes", "--format", fmt, "--where", ONE_ROBOT, "-o", str(out), "--json",
                    "--store", str(store.root), *extra)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def chosen(store: Store) -> list[str]:
    return [r["episode_id"] for r in store.query(f"SELECT episode_id FROM episodes WHERE {ONE_ROBOT} "
                                                 "ORDER BY created_at, episode_id")]


def steps(store: Store) -> int:
    return int(store.query(f"SELECT sum(num_steps) AS n FROM episodes WHERE {ONE_ROBOT}")[0]["n"])


def reference(store: Store):  # type: ignore[no-untyped-def]
    """The chosen episodes' transitions as the store loads them."""
    design = store.query(f"SELECT DISTINCT design_id FROM episodes WHERE {ONE_ROBOT}")[0]["design_id"]
    return store.load_transitions("halfcheetah", "hc2", design_ids=[design])


def test_minari_loads_the_dataset(store: Store, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import minari

    shown = export(store, "minari", tmp_path / "hc2-v0")
    total = steps(store)
    assert (shown["episodes"], shown["steps"], shown["control_dt"]) == (3, total, CONTROL_DT)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset = minari.load_dataset("hc2-v0")
    assert dataset.total_episodes == 3 and dataset.total_steps == total
    assert dataset.observation_space.shape == (9,) and dataset.action_space.shape == (2,)
    stored = reference(store)
    start = 0
    for episode in dataset.iterate_episodes():
        t = len(episode.rewards)
        obs = np.concatenate([stored.obs_global[start:start + t].numpy(), stored.obs_nodes[start:start + t].numpy().reshape(t, -1)], 1)
        np.testing.assert_array_equal(episode.observations[:-1], obs)
        np.testing.assert_array_equal(episode.actions, stored.action[start:start + t].numpy())
        np.testing.assert_array_equal(episode.rewards, stored.reward[start:start + t].numpy())
        np.testing.assert_array_equal(episode.terminations, stored.terminated[start:start + t].numpy())
        np.testing.assert_array_equal(episode.observations[-1, :5], stored.next_obs_global[start + t - 1].numpy())
        start += t
    assert start == total


def test_lerobot_dataset_has_the_v3_layout(store: Store, tmp_path: Path) -> None:
    """What LeRobot's reader opens (lerobot.datasets.utils, codebase v3.0): info.json with fps and
    features, the frames at data_path, episodes metadata whose index ranges cover the frames,
    tasks indexed by their text, stats per feature; timestamps frame_index / fps within
    LeRobot's sync tolerance of 1e-4 s."""
    import pandas as pd

    out = tmp_path / "hc2-lerobot"
    shown = export(store, "lerobot", out)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == pytest.approx(1 / CONTROL_DT) == shown["fps"]
    assert set(info) == {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
                         "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
                         "features"}  # LeRobot's keys only; sgmorph's are beside them
    ours = json.loads((out / "meta" / "sgmorph.json").read_text())
    assert (ours["family"], ours["morphology"], ours["design"]) == ("halfcheetah", "hc2", list(DESIGN))
    assert ours["episode_ids"] == chosen(store)
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, steps(store) + 3, 1)
    frames = pq.read_table(out / info["data_path"].format(chunk_index=0, file_index=0))
    assert set(frames.column_names) == set(info["features"])
    arrow_names = {"float": "float32", "int64": "int64", "bool": "bool"}
    for name, feature in info["features"].items():
        kind = frames.column(name).type
        listed = pa.types.is_fixed_size_list(kind)
        assert [kind.list_size if listed else 1] == feature["shape"], name
        assert arrow_names[str(kind.value_type if listed else kind)] == feature["dtype"], name
    episodes = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["dataset_to_index"] - e["dataset_from_index"] for e in episodes] == [e["length"] for e in episodes]
    index = frames.column("episode_index").to_numpy()
    for e in episodes:
        assert (index[e["dataset_from_index"]:e["dataset_to_index"]] == e["episode_index"]).all()
    fps = info["fps"]
    timestamps, frame_index = frames.column("timestamp").to_numpy(), frames.column("frame_index").to_numpy()
    assert np.abs(timestamps - frame_index / fps).max() < 1e-4
    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")
    assert list(tasks["task_index"]) == [0] and "halfcheetah/hc2" in tasks.index[0]
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 9 and stats["action"]["max"][0] <= 1.0
    final = frames.column("final_state").to_numpy()
    assert final.sum() == 3 and (frames.column("next.done").to_numpy() == final).all()


@pytest.mark.parametrize("fmt, name, data", [("minari", "hc2-v0", "data/main_data.hdf5"),
                                             ("lerobot", "hc2-lerobot", "data/chunk-000/file-000.parquet")])
def test_import_brings_back_the_same_transitions(store: Store, tmp_path: Path, fmt: str, name: str, data: str) -> None:
    shown = export(store, fmt, tmp_path / name)
    back = Store(tmp_path / "back")
    result = invoke("import", str(tmp_path / name / data), "--mapping", shown["mapping"], "--store", str(back.root))
    assert result.exit_code == 0, result.output
    got, want = back.load_transitions("halfcheetah", "hc2"), reference(store)
    assert len(got) == len(want) == steps(store)
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(got, field).numpy(), getattr(want, field).numpy(), err_msg=field)
    periods = back.query("SELECT DISTINCT json_extract(provenance, '$.control_dt')::DOUBLE AS dt FROM episodes")
    assert periods == [{"dt": pytest.approx(CONTROL_DT, rel=1e-12)}]


def test_fps_is_the_control_period_of_the_episodes(store: Store, tmp_path: Path) -> None:
    """Episodes imported at 50 Hz record a 0.02 s control period, and their LeRobot dataset says
    fps 50; a simulated episode's steps are stamped with its simulated time."""
    shown = export(store, "minari", tmp_path / "hc2-v0")
    mapping = Path(shown["mapping"])
    mapping.write_text(mapping.read_text().replace(f"control_rate_hz: {1 / CONTROL_DT!r}", "control_rate_hz: 50.0"))
    lab = tmp_path / "lab"
    assert invoke("import", str(tmp_path / "hc2-v0" / "data" / "main_data.hdf5"), "--mapping", str(mapping),
                  "--store", str(lab)).exit_code == 0
    result = export(Store(lab), "lerobot", tmp_path / "lab-lerobot")
    assert result["control_dt"] == 0.02 and json.loads((tmp_path / "lab-lerobot" / "meta" / "info.json").read_text())["fps"] == 50.0
    first = chosen(store)[0]
    stamps = store.query(f"SELECT timestamp_ns FROM steps WHERE episode_id = '{first}' ORDER BY frame_index")
    assert [r["timestamp_ns"] for r in stamps] == simulated_timestamps(len(stamps), CONTROL_DT).tolist()


@pytest.mark.parametrize("args, message", [
    (["--format", "minari", "-o", "{tmp}/hc2-v0", "--where", "true"], "chooses episodes of 3 robots"),
    (["--format", "lerobot", "-o", "{tmp}/x", "--where", "morphology = 'hc9'"], "no episode of"),
    (["--format", "lerobot", "-o", "{tmp}/x", "--where", "nonsense ="], "export-episodes --where 'nonsense ='"),
    (["--format", "minari", "-o", "{tmp}/hc2", "--where", ONE_ROBOT], "a Minari dataset's folder is named by its id"),
    (["--format", "lerobot", "-o", "{tmp}/no/such/x", "--where", ONE_ROBOT], "does not exist (create it first)"),
    (["--format", "lerobot", "-o", "{tmp}/taken", "--where", ONE_ROBOT], "taken: exists already (--force replaces it)"),
])
def test_bad_input_is_one_line_and_writes_nothing(store: Store, tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "taken").mkdir()
    before = sorted(tmp_path.rglob("*"))
    files = sorted(store.root.rglob("*"))
    line = one_line_error(invoke("export-episodes", *[a.replace("{tmp}", str(tmp_path)) for a in args],
                                 "--store", str(store.root)))
    assert message in line
    assert sorted(tmp_path.rglob("*")) == before and sorted(store.root.rglob("*")) == files


def test_force_replaces_a_dataset(store: Store, tmp_path: Path) -> None:
    out = tmp_path / "hc2-lerobot"
    (out / "old").mkdir(parents=True)
    assert invoke("export-episodes", "--format", "lerobot", "-o", str(out), "--store", str(store.root),
                  "--where", ONE_ROBOT).exit_code == 1
    export(store, "lerobot", out, "--force")
    assert not (out / "old").exists() and (out / "meta" / "info.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hc2-lerobot"]  # no temporary folder left beside it


def test_a_relative_folder_is_written_where_it_says(store: Store, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import minari

    monkeypatch.chdir(tmp_path)
    export(store, "minari", Path("hc2-v0"))
    assert minari.MinariDataset(tmp_path / "hc2-v0" / "data").total_steps == steps(store)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hc2-v0"]
