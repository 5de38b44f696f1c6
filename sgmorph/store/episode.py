"""One episode as arrays (what collect and the importers hand to the store), and the Arrow
tables a batch of episodes becomes."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

import sgmorph
from sgmorph.errors import StoreError
from sgmorph.morphology import Morphology, design_id
from sgmorph.morphology.task import CONTROL_DT, GLOBAL_DIM, NODE_DIM
from sgmorph.store.provenance import batch_provenance, private
from sgmorph.store.schema import table_schema

SOURCES = ("sim", "lab")
GLOBAL_NAMES = ("torso.height", "torso.x_velocity", "torso.pitch", "torso.pitch_velocity", "torso.z_velocity")


@dataclass
class Episode:
    """Transitions of one episode: T rows of (s, a, r, s', terminated, truncated) for N nodes,
    one every `control_dt` seconds; `timestamp_ns` is when each row's state s was observed
    (a recording's clock; for a simulated episode, left None, the simulated time since its reset)."""

    obs_global: np.ndarray  # [T, 5] float32
    obs_nodes: np.ndarray  # [T, N, 2] float32
    action: np.ndarray  # [T, N] float32
    reward: np.ndarray  # [T] float32
    next_obs_global: np.ndarray  # [T, 5]
    next_obs_nodes: np.ndarray  # [T, N, 2]
    terminated: np.ndarray  # [T] bool
    truncated: np.ndarray  # [T] bool
    timestamp_ns: np.ndarray | None = None  # [T] int64
    control_dt: float = CONTROL_DT  # seconds per step
    source: str = "sim"
    policy: str = "random"
    seed: int | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(np.shape(self.reward)[0])

    @property
    def episode_return(self) -> float:
        return float(np.sum(self.reward, dtype=np.float64))


def _as(value: Any, shape: tuple[int, ...], dtype: type, name: str, k: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise StoreError(f"episode {k}: {name} has shape {arr.shape}, expected {shape}")
    if dtype is np.float32 and not np.all(np.isfinite(arr)):
        raise StoreError(f"episode {k}: {name} contains NaN or infinite values")
    return arr.astype(dtype, copy=False)


def check_episode(ep: Episode, num_nodes: int, k: int) -> Episode:
    """The episode with its arrays cast to the store's dtypes; StoreError naming the first bad field."""
    t = len(ep)
    if t < 1:
        raise StoreError(f"episode {k}: has no steps")
    if ep.source not in SOURCES:
        raise StoreError(f"episode {k}: source must be one of {', '.join(SOURCES)}, got {ep.source!r}")
    if not (np.isfinite(ep.control_dt) and ep.control_dt > 0):
        raise StoreError(f"episode {k}: control_dt must be a positive number of seconds, got {ep.control_dt!r}")
    stamps = ep.timestamp_ns
    if stamps is None and ep.source == "sim":
        stamps = simulated_timestamps(t, ep.control_dt)
    g, n = (t, GLOBAL_DIM), (t, num_nodes, NODE_DIM)
    return Episode(
        obs_global=_as(ep.obs_global, g, np.float32, "obs_global", k),
        obs_nodes=_as(ep.obs_nodes, n, np.float32, "obs_nodes", k),
        action=_as(ep.action, (t, num_nodes), np.float32, "action", k),
        reward=_as(ep.reward, (t,), np.float32, "reward", k),
        next_obs_global=_as(ep.next_obs_global, g, np.float32, "next_obs_global", k),
        next_obs_nodes=_as(ep.next_obs_nodes, n, np.float32, "next_obs_nodes", k),
        terminated=_as(ep.terminated, (t,), np.bool_, "terminated", k),
        truncated=_as(ep.truncated, (t,), np.bool_, "truncated", k),
        timestamp_ns=None if stamps is None else _as(stamps, (t,), np.int64, "timestamp_ns", k),
        control_dt=float(ep.control_dt),
        source=ep.source,
        policy=str(ep.policy),
        seed=None if ep.seed is None else int(ep.seed),
        provenance=dict(ep.provenance),
    )


def simulated_timestamps(steps: int, control_dt: float) -> np.ndarray:
    """The simulated time (ns since the reset) of each of `steps` states of an episode."""
    return np.round(np.arange(steps) * control_dt * 1e9).astype(np.int64)


def _fixed(parts: list[np.ndarray], width: int) -> pa.Array:
    flat = np.concatenate([p.reshape(-1) for p in parts])
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), width)


def batch_tables(
    morphology: Morphology, design: np.ndarray, episodes: list[Episode], batch: str, provenance: str = "full"
) -> tuple[pa.Table, pa.Table, list[str]]:
    """(steps table, episodes table, episode ids) of one batch, in the store's schemas, its
    provenance as the store's setting `provenance` says (sgmorph.store.settings)."""
    recorded = private if provenance == "private" else dict
    n = morphology.dof
    eps = [check_episode(ep, n, k) for k, ep in enumerate(episodes)]
    ids = [f"{batch}-{k:04d}" for k in range(len(eps))]
    lengths = np.array([len(ep) for ep in eps], dtype=np.int64)
    owner = pa.DictionaryArray.from_arrays(
        pa.array(np.repeat(np.arange(len(eps), dtype=np.int32), lengths)), pa.array(ids, pa.string())
    )
    if any(ep.timestamp_ns is not None for ep in eps):
        stamps = [ep.timestamp_ns if ep.timestamp_ns is not None else np.full(len(ep), -1) for ep in eps]
        flat = np.concatenate(stamps)
        timestamps = pa.array(flat, pa.int64(), mask=flat < 0)
    else:
        timestamps = pa.nulls(int(lengths.sum()), pa.int64())
    steps = pa.Table.from_arrays(
        [
            owner.dictionary_decode(),
            pa.array(np.concatenate([np.arange(len(ep), dtype=np.int32) for ep in eps])),
            timestamps,
            _fixed([ep.obs_global for ep in eps], GLOBAL_DIM),
            _fixed([ep.obs_nodes for ep in eps], NODE_DIM * n),
            _fixed([ep.action for ep in eps], n),
            pa.array(np.concatenate([ep.reward for ep in eps])),
            _fixed([ep.next_obs_global for ep in eps], GLOBAL_DIM),
            _fixed([ep.next_obs_nodes for ep in eps], NODE_DIM * n),
            pa.array(np.concatenate([ep.terminated for ep in eps])),
            pa.array(np.concatenate([ep.truncated for ep in eps])),
        ],
        schema=table_schema("steps").arrow_schema(n),
    )
    now = time.time_ns()
    did = design_id(design)
    meta = pa.Table.from_pylist(
        [
            {
                "episode_id": ids[k],
                "batch": batch,
                "design_id": did,
                "design": [float(v) for v in design],
                "source": ep.source,
                "policy": ep.policy,
                "seed": ep.seed,
                "num_steps": len(ep),
                "return": ep.episode_return,
                "terminated": bool(ep.terminated[-1]),
                "truncated": bool(ep.truncated[-1]),
                "start.observation.global": ep.obs_global[0].tolist(),
                "start.observation.nodes": ep.obs_nodes[0].reshape(-1).tolist(),
                "created_at": now,
                "sgmorph_version": sgmorph.__version__,
                "provenance": json.dumps(recorded(batch_provenance({**ep.provenance, "control_dt": ep.control_dt},
                                                                   ep.policy, ep.seed)), sort_keys=True, default=str),
            }
            for k, ep in enumerate(eps)
        ],
        schema=table_schema("episodes").arrow_schema(),
    )
    return steps, meta, ids


def morphology_table(morphology: Morphology, spec_hash: str) -> pa.Table:
    """The one-row morphologies table of a morphology: graph, design space, element names."""
    space, nodes = morphology.design_space, morphology.graph.nodes
    row = {
        "spec_hash": spec_hash,
        "dof": morphology.dof,
        "nodes": list(nodes),
        "parents": list(morphology.graph.parents),
        "design_names": space.names,
        "design_low": space.low.tolist(),
        "design_high": space.high.tolist(),
        "observation_global_names": list(GLOBAL_NAMES),
        "observation_nodes_names": [f"{node}.{q}" for node in nodes for q in ("q", "qdot")],
        "action_names": [f"{node}.action" for node in nodes],
        "spec": json.dumps(morphology.to_json(), sort_keys=True),
        "created_at": time.time_ns(),
        "sgmorph_version": sgmorph.__version__,
    }
    return pa.Table.from_pylist([row], schema=table_schema("morphologies").arrow_schema())
