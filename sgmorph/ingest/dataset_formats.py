"""The two dataset layouts `export-episodes` writes (docs/importing.md, "Exporting episodes").

- **Minari** (0.5, which reads datasets of Minari 0.4 and 0.5): `data/metadata.json` and
  `data/main_data.hdf5`, written with Minari's own storage class, so Minari's reader takes them
  as it would its own: one group `episode_k` per episode with observations [T+1, 5+2N] (the
  flat observation of MorphEnv), actions [T, N], rewards, terminations, truncations [T].
- **LeRobot** (codebase v3.0, what lerobot 0.4 and later read): `meta/info.json` (with `fps`
  from the control period), `meta/stats.json`, `meta/tasks.parquet`,
  `meta/episodes/chunk-000/file-000.parquet`, the frames in
  `data/chunk-000/file-000.parquet`, and sgmorph's own `meta/sgmorph.json` (the robot, the
  design, the control period, the stored episode ids), written with pyarrow. An episode of T steps has T + 1
  frames: frame k holds the state s_k, the action a_k and `next.reward` r_k; the last frame is
  the state the last action led to (`final_state`, action 0, reward 0, `next.done`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import sgmorph
from sgmorph.errors import SgmorphError
from sgmorph.morphology import Morphology
from sgmorph.morphology.task import GLOBAL_DIM, NODE_DIM
from sgmorph.store import Episode
from sgmorph.store.episode import GLOBAL_NAMES

LEROBOT_VERSION = "v3.0"
LEROBOT_CHUNK_SIZE = 1000
LEROBOT_FILE_SIZE_MB = 100
LEROBOT_FILE = "chunk-000/file-000.parquet"
"""Every LeRobot file of an export is the first of its kind (one data file holds all frames)."""


class DatasetFormatError(SgmorphError):
    """A dataset format's writer is not installed."""


def observation_names(morphology: Morphology) -> list[str]:
    """Names of the flat observation's elements: the global state, then (q, qdot) per node."""
    return [*GLOBAL_NAMES, *(f"{node}.{q}" for node in morphology.graph.nodes for q in ("q", "qdot"))]


def states(ep: Episode) -> np.ndarray:
    """All T + 1 flat observations [T+1, 5+2N] float32 of an episode."""
    n = ep.obs_nodes.shape[1]
    first = np.concatenate([ep.obs_global, ep.obs_nodes.reshape(len(ep), NODE_DIM * n)], axis=1)
    last = np.concatenate([ep.next_obs_global[-1], ep.next_obs_nodes[-1].reshape(-1)])
    return np.vstack([first, last[None]]).astype(np.float32)


def description(meta: dict[str, Any]) -> str:
    return (f"sgmorph episodes of {meta['family']}/{meta['morphology']}, design {meta['design']}, one step every "
            f"{meta['control_dt']} s (planar PyBullet locomotion; observation and action layout in sgmorph's "
            "docs/importing.md)")


def write_minari(folder: Path, dataset_id: str, morphology: Morphology, episodes: Sequence[Episode],
                 meta: dict[str, Any]) -> None:
    """A Minari dataset in `folder` (its `data/`), named `dataset_id`, with Minari's storage class."""
    try:
        import gymnasium as gym
        from minari import __version__ as minari_version
        from minari.data_collector.episode_buffer import EpisodeBuffer
        from minari.dataset.minari_storage import MinariStorage
    except ImportError:
        raise DatasetFormatError("export-episodes --format minari needs the minari package: "
                                 "pip install 'sgmorph[minari]'") from None
    size = GLOBAL_DIM + NODE_DIM * morphology.dof
    storage = MinariStorage.new(
        folder / "data", data_format="hdf5",
        observation_space=gym.spaces.Box(-np.inf, np.inf, (size,), np.float32),
        action_space=gym.spaces.Box(-1.0, 1.0, (morphology.dof,), np.float32))
    storage.update_metadata({
        "dataset_id": dataset_id, "minari_version": minari_version, "algorithm_name": "sgmorph",
        "description": description(meta), "requirements": [], "sgmorph": json.dumps({**meta, "observation_names": observation_names(morphology),
                                                    "action_names": list(morphology.graph.nodes),
                                                    "sgmorph_version": sgmorph.__version__})})
    storage.update_episodes(
        EpisodeBuffer(id=k, observations=states(ep), actions=ep.action.astype(np.float32),
                      rewards=ep.reward.astype(np.float64), terminations=ep.terminated.astype(bool),
                      truncations=ep.truncated.astype(bool))
        for k, ep in enumerate(episodes))


def _vector(values: np.ndarray) -> pa.Array:
    """Rows of a 2-D float32 array as LeRobot's fixed-size list column."""
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), pa.float32()), values.shape[1])


def lerobot_frames(episodes: Sequence[Episode], control_dt: float) -> pa.Table:
    """The frames table of a LeRobot dataset (module docstring: T + 1 frames per episode)."""
    parts: dict[str, list[np.ndarray]] = {}
    for k, ep in enumerate(episodes):
        t = len(ep)
        last = np.arange(t + 1) == t
        frame = {
            "observation.state": states(ep),
            "action": np.vstack([ep.action, np.zeros((1, ep.action.shape[1]))]).astype(np.float32),
            "next.reward": np.append(ep.reward, 0.0).astype(np.float32),
            "next.done": last,
            "next.terminated": np.append(ep.terminated, False),
            "next.truncated": np.append(ep.truncated, False),
            "final_state": last,
            "timestamp": (np.arange(t + 1) * control_dt).astype(np.float32),
            "frame_index": np.arange(t + 1, dtype=np.int64),
            "episode_index": np.full(t + 1, k, dtype=np.int64),
        }
        for key, value in frame.items():
            parts.setdefault(key, []).append(value)
    columns = {key: np.concatenate(values) for key, values in parts.items()}
    rows = len(columns["frame_index"])
    columns["index"] = np.arange(rows, dtype=np.int64)
    columns["task_index"] = np.zeros(rows, dtype=np.int64)
    return pa.table({key: _vector(v) if v.ndim == 2 else pa.array(v) for key, v in columns.items()})


def lerobot_features(morphology: Morphology) -> dict[str, dict[str, Any]]:
    """`features` of info.json: dtype, shape and element names of each frame column."""
    scalar = {"shape": [1], "names": None}
    return {
        "observation.state": {"dtype": "float32", "shape": [GLOBAL_DIM + NODE_DIM * morphology.dof],
                              "names": observation_names(morphology)},
        "action": {"dtype": "float32", "shape": [morphology.dof], "names": [f"{n}.action" for n in morphology.graph.nodes]},
        "next.reward": {"dtype": "float32", **scalar}, "next.done": {"dtype": "bool", **scalar},
        "next.terminated": {"dtype": "bool", **scalar}, "next.truncated": {"dtype": "bool", **scalar},
        "final_state": {"dtype": "bool", **scalar}, "timestamp": {"dtype": "float32", **scalar},
        **{key: {"dtype": "int64", **scalar} for key in ("frame_index", "episode_index", "index", "task_index")},
    }


def lerobot_stats(frames: pa.Table) -> dict[str, dict[str, list[float]]]:
    """stats.json: min, max, mean, std and count of every numeric frame column (per element)."""
    out = {}
    for name in frames.column_names:
        col = frames.column(name).combine_chunks()
        values = col.flatten().to_numpy().reshape(len(col), -1) if pa.types.is_fixed_size_list(col.type) else \
            col.to_numpy(zero_copy_only=False).reshape(-1, 1)
        values = values.astype(np.float64)
        out[name] = {"min": values.min(0).tolist(), "max": values.max(0).tolist(), "mean": values.mean(0).tolist(),
                     "std": values.std(0).tolist(), "count": [len(values)]}
    return out


def _tasks_table(task: str) -> pa.Table:
    """meta/tasks.parquet: the one task as the index of a pandas frame with column task_index,
    the form LeRobot reads with pandas.read_parquet."""
    pandas_meta = {"index_columns": ["task"], "column_indexes": [], "columns": [
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
         "metadata": None}], "creator": {"library": "pyarrow", "version": pa.__version__}}
    table = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([task])})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def write_lerobot(folder: Path, morphology: Morphology, episodes: Sequence[Episode], meta: dict[str, Any]) -> None:
    """A LeRobot v3.0 dataset in `folder` (module docstring), written with pyarrow."""
    frames = lerobot_frames(episodes, float(meta["control_dt"]))
    (folder / "data" / "chunk-000").mkdir(parents=True)
    (folder / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(frames, folder / "data" / LEROBOT_FILE)
    lengths = np.array([len(ep) + 1 for ep in episodes], dtype=np.int64)
    ends = np.cumsum(lengths)
    task = description(meta)
    zeros = [0] * len(episodes)
    pq.write_table(pa.table({
        "episode_index": pa.array(np.arange(len(episodes), dtype=np.int64)),
        "tasks": pa.array([[task]] * len(episodes), pa.list_(pa.string())),
        "length": pa.array(lengths), "data/chunk_index": zeros, "data/file_index": zeros,
        "dataset_from_index": pa.array(ends - lengths), "dataset_to_index": pa.array(ends),
        "meta/episodes/chunk_index": zeros, "meta/episodes/file_index": zeros,
    }), folder / "meta" / "episodes" / LEROBOT_FILE)
    pq.write_table(_tasks_table(task), folder / "meta" / "tasks.parquet")
    info = {
        "codebase_version": LEROBOT_VERSION, "robot_type": f"sgmorph-{morphology.family}-{morphology.id}",
        "total_episodes": len(episodes), "total_frames": int(ends[-1]), "total_tasks": 1,
        "chunks_size": LEROBOT_CHUNK_SIZE, "data_files_size_in_mb": LEROBOT_FILE_SIZE_MB,
        "video_files_size_in_mb": 2 * LEROBOT_FILE_SIZE_MB, "fps": 1.0 / float(meta["control_dt"]),
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", "video_path": None,
        "features": lerobot_features(morphology),
    }
    (folder / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n", encoding="utf-8")
    # beside info.json, not in it: LeRobot may read info.json into a record of its own keys
    (folder / "meta" / "sgmorph.json").write_text(json.dumps(meta, indent=4) + "\n", encoding="utf-8")
    (folder / "meta" / "stats.json").write_text(json.dumps(lerobot_stats(frames), indent=4) + "\n", encoding="utf-8")
