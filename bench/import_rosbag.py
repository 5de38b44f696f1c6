"""Benchmark: import a 1-hour ROS 2 recording of a 6-joint robot (HalfCheetah hc6):
JointState at 500 Hz, Imu at 200 Hz, Odometry, a custom command topic and rewards at the
control rate. Target: ≤ 60 s end to end, store write included.

    python -m bench.import_rosbag [--storage sqlite3|mcap] [--minutes 60] [--runs 3] [--cache DIR]

The recording is generated once (from synthetic smooth trajectories, with the project's own
exporter) and cached. Reported: medians over runs of the whole import, and of its parts,
with the vectorised CDR decoder against the plain reference (one deserialize_cdr per message).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from sgmorph.ingest import export, import_recording, load_mapping
from sgmorph.ingest.cdr import decode_fields, decode_fields_slow
from sgmorph.ingest.rosbag import typestore_for
from sgmorph.morphology import get_morphology
from sgmorph.store import Episode, Store

DATASETS = Path(__file__).resolve().parent.parent / "datasets"
STEPS = 600


def synthetic_episodes(n_nodes: int, count: int, seed: int = 0) -> list[Episode]:
    """Smooth random trajectories in observation units (sums of sinusoids), random actions."""
    rng = np.random.default_rng(seed)
    t = np.arange(STEPS + 1) * export.CONTROL_DT
    out = []
    for _ in range(count):
        freq = rng.uniform(0.3, 3.0, size=(5 + 2 * n_nodes, 1))
        phase = rng.uniform(0, 2 * np.pi, size=(5 + 2 * n_nodes, 1))
        s = (0.3 * np.sin(2 * np.pi * freq * t + phase)).T.astype(np.float32)
        s[:, 0] -= s[0, 0]  # height relative to the start
        g, nodes = s[:, :5], s[:, 5:].reshape(STEPS + 1, n_nodes, 2)
        out.append(Episode(
            obs_global=g[:-1], obs_nodes=nodes[:-1], action=rng.uniform(-1, 1, (STEPS, n_nodes)).astype(np.float32),
            reward=np.maximum(g[1:, 1] / 3.0, 0).astype(np.float32), next_obs_global=g[1:], next_obs_nodes=nodes[1:],
            terminated=np.zeros(STEPS, bool), truncated=np.eye(STEPS, dtype=bool)[-1]))
    return out


def mapping_for_hc6(folder: Path) -> Path:
    """datasets/rosbag.mapping.yaml with hc6's nodes (every node's joint is <node>_joint)."""
    nodes = get_morphology("halfcheetah", "hc6").graph.nodes
    table = "{" + ", ".join(f"{n}: {export.joint_name(n)}" for n in nodes) + "}"
    text = (DATASETS / "rosbag.mapping.yaml").read_text()
    text = text.replace("morphology: hc3b, design: [0.45, 0.35, 0.4]", f"morphology: hc6, design: [{', '.join(['0.4'] * 6)}]")
    text = text.replace("{bthigh: bthigh_joint, bshin: bshin_joint, fthigh: fthigh_joint}", table)
    path = folder / "hc6.mapping.yaml"
    path.write_text(text)
    shutil.copy(DATASETS / "MotorCommand.msg", folder / "MotorCommand.msg")
    return path


def recording(cache: Path, storage: str, minutes: float) -> Path:
    """The cached bag (written on first use)."""
    bag = cache / f"hc6-{minutes:g}min-{storage}-bag"
    if not (bag / "metadata.yaml").exists():
        shutil.rmtree(bag, ignore_errors=True)
        count = int(np.ceil(minutes * 60 / (STEPS * export.CONTROL_DT)))  # `minutes` of data, plus 1 s gaps
        start = time.perf_counter()
        export.write_rosbag(bag, get_morphology("halfcheetah", "hc6"), synthetic_episodes(6, count), storage,
                            joint_hz=500, imu_hz=200, odom_hz=100)
        print(f"wrote {bag} ({count} episodes) in {time.perf_counter() - start:.0f} s")
    return bag


def parts(bag: Path, mapping_path: Path) -> dict[str, float]:
    """Seconds for reading raw /joint_states messages and decoding them, fast and reference."""
    typestore = typestore_for(load_mapping(mapping_path))
    start = time.perf_counter()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/joint_states"]
        raws = [raw for _, _, raw in reader.messages(conns)]
    read_s = time.perf_counter() - start
    start = time.perf_counter()
    decode_fields(typestore, "sensor_msgs/msg/JointState", raws, {"name", "position", "velocity"})
    fast_s = time.perf_counter() - start
    start = time.perf_counter()
    decode_fields_slow(typestore, "sensor_msgs/msg/JointState", raws, {"name", "position", "velocity"})
    slow_s = time.perf_counter() - start
    return {"messages": len(raws), "read_s": read_s, "decode_vectorised_s": fast_s, "decode_reference_s": slow_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--storage", choices=["sqlite3", "mcap"], default="sqlite3")
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "sgmorph-bench")
    args = parser.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    bag = recording(args.cache, args.storage, args.minutes)
    mapping = mapping_for_hc6(args.cache)
    totals, steps = [], 0
    for run in range(args.runs):
        root = Path(tempfile.mkdtemp(prefix="store-", dir=args.cache))
        start = time.perf_counter()
        report = import_recording(bag, mapping, Store(root))
        totals.append(time.perf_counter() - start)
        steps = report.steps
        shutil.rmtree(root)
        print(f"run {run + 1}: {totals[-1]:.1f} s, {report.episodes} episodes, {report.steps} steps")
    detail = [parts(bag, mapping) for _ in range(1)]
    result = {
        "storage": args.storage, "minutes": args.minutes, "bag_bytes": sum(p.stat().st_size for p in bag.iterdir()),
        "steps": steps, "import_median_s": statistics.median(totals), "import_runs_s": totals,
        "joint_states": detail[0], "python": platform.python_version(), "machine": platform.machine(),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
