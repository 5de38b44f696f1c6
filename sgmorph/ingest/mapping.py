"""The import mapping: a YAML (or JSON) file, validated against schemas/mapping.schema.json,
that says where each part of an sgmorph episode is in a lab recording (docs/importing.md)."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from sgmorph.errors import ImportDataError
from sgmorph.userfiles import read_yaml

GLOBAL_FIELDS = ("height", "x_velocity", "pitch", "pitch_velocity", "z_velocity")
"""The global state s^g, in the simulator's order."""

UNITS = {
    "": 1.0, "m": 1.0, "cm": 1e-2, "mm": 1e-3, "m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3,
    "rad": 1.0, "deg": math.pi / 180, "rad/s": 1.0, "deg/s": math.pi / 180, "N*m": 1.0,
}  # fmt: skip
TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}


@dataclass(frozen=True)
class Signal:
    """One scalar signal in the recording and how to convert it to SI (or observation) units."""

    where: str
    field: str | None = None
    topic: str | None = None
    fields: tuple[str, ...] | None = None
    index: int | None = None
    joint: str | None = None
    factor: float = 1.0
    offset: float = 0.0
    range: tuple[float, float] | None = None
    derive: str | None = None
    order: str = "xyzw"
    relative_to_start: bool = False

    def convert(self, raw: Any) -> Any:
        """si = unit(raw) * scale + offset (unit factor and scale folded into `factor`)."""
        return raw * self.factor + self.offset


@dataclass(frozen=True)
class NodeSignals:
    """Position, velocity (None: differentiate the position) and command of one graph node."""

    position: Signal | None
    velocity: Signal | None
    command: Signal | None


@dataclass(frozen=True)
class Mapping:
    """A parsed mapping file. `raw` is the file's content; `hash` identifies it (and its .msg files)."""

    path: Path
    raw: dict[str, Any]
    hash: str
    control_rate_hz: float | None
    values: str
    time_source: str
    time_field: str | None
    time_factor_ns: float
    types: tuple[tuple[str, str], ...]
    split: str
    split_topic: str | None
    split_field: str | None
    gap_s: float | None
    flags: tuple[str, ...]
    min_steps: int
    global_signals: dict[str, Signal]
    nodes: dict[str, NodeSignals]
    joint_topic: str | None
    joint_zero: str
    joint_ignore: tuple[str, ...]
    action_topic: str | None
    action_kind: str
    action_ignore: tuple[str, ...]
    reward: Signal | None
    terminated: Signal | None
    robot: dict[str, Any] = field(default_factory=dict)
    action_kp: float = 0.0
    action_kd: float = 0.0
    """PD gains of action.kind position (N·m/rad, N·m·s/rad): see sgmorph.ingest.assemble.pd_torque."""
    allow_out_of_range: bool = False
    """joints.allow_out_of_range: import joint angles outside the motor range instead of refusing them."""


@lru_cache(maxsize=1)
def _schema() -> dict[str, Any]:
    return json.loads(resources.files("sgmorph_schemas").joinpath("mapping.schema.json").read_text())


def _signal(spec: dict[str, Any], where: str, **defaults: Any) -> Signal:
    lo_hi = spec.get("range", defaults.pop("range", None))
    if lo_hi is not None and not lo_hi[0] <= lo_hi[1]:
        raise ImportDataError(f"{where}.range: low {lo_hi[0]} is above high {lo_hi[1]}")
    unit = spec.get("unit", defaults.pop("unit", ""))
    return Signal(
        where=where,
        field=spec.get("field"),
        topic=spec.get("topic", defaults.pop("topic", None)),
        fields=tuple(spec["fields"]) if "fields" in spec else None,
        index=spec.get("index"),
        joint=defaults.pop("joint", None),
        factor=UNITS[unit] * float(spec.get("scale", 1.0)),
        offset=float(spec.get("offset", 0.0)),
        range=tuple(lo_hi) if lo_hi is not None else None,
        derive=spec.get("derive"),
        order=spec.get("order", "xyzw"),
        relative_to_start=bool(spec.get("relative_to_start", False)),
    )


def _node_signals(spec: dict[str, Any]) -> tuple[dict[str, NodeSignals], str | None, str | None]:
    joints, action = spec["joints"], spec["action"]
    pos_unit = joints.get("unit", "rad")
    command_unit = {"torque": "N*m", "position": pos_unit}.get(action.get("kind", "normalised"), "")
    vel_unit = joints.get("velocity_unit", "rad/s" if pos_unit == "rad" else "deg/s")
    nodes: dict[str, NodeSignals] = {}
    for node in list(joints["nodes"]) + [n for n in action["nodes"] if n not in joints["nodes"]]:
        j, a = joints["nodes"].get(node), action["nodes"].get(node)
        common = {"range": joints.get("range")}
        if isinstance(j, str):
            position = _signal({"field": joints.get("position", "position").format(joint=j)},
                               f"joints.nodes.{node}", topic=joints.get("topic"), joint=j, unit=pos_unit, **common)
            velocity = None
            if "velocity" in joints:
                velocity = _signal({"field": joints["velocity"].format(joint=j)}, f"joints.nodes.{node}.velocity",
                                   topic=joints.get("topic"), joint=j, unit=vel_unit)
        elif isinstance(j, dict):
            position = _signal(j["position"], f"joints.nodes.{node}.position", unit=pos_unit, **common) if "position" in j else None
            velocity = _signal(j["velocity"], f"joints.nodes.{node}.velocity", unit=vel_unit) if "velocity" in j else None
        else:
            position = velocity = None
        if isinstance(a, str):
            command = _signal({"field": action.get("field", "effort").format(joint=a)}, f"action.nodes.{node}",
                              topic=action.get("topic"), joint=a, unit=command_unit)
        elif isinstance(a, dict) and "command" in a:
            command = _signal(a["command"], f"action.nodes.{node}.command", unit=command_unit)
        else:
            command = None
        nodes[node] = NodeSignals(position, velocity, command)
    return nodes, joints.get("topic"), action.get("topic")


def parse_mapping(spec: dict[str, Any], path: Path, extra_bytes: bytes = b"") -> Mapping:
    """Validate a mapping (already loaded from `path`) and build the typed Mapping."""
    errors = sorted(jsonschema.Draft202012Validator(_schema()).iter_errors(spec), key=lambda e: list(e.path))
    if errors:
        err = errors[0]
        where = "/".join(str(p) for p in err.path) or "(top level)"
        raise ImportDataError(f"{path}: {where}: {err.message}")
    episodes = spec.get("episodes", {})
    split = episodes.get("split", "file")
    needs = {"column": "field", "gap": "gap_s", "flags": "flags"}
    if split in needs and needs[split] not in episodes:
        raise ImportDataError(f"{path}: episodes: split '{split}' needs '{needs[split]}'")
    if spec["action"].get("kind") == "position" and spec.get("values") == "observation":
        raise ImportDataError(f"{path}: action: kind 'position' needs values: physical (targets in joints' units)")
    time = spec.get("time", {})
    nodes, joint_topic, action_topic = _node_signals(spec)
    canonical = json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()
    reward, terminated = spec.get("reward", {"compute": "locomotion"}), spec.get("terminated", {"compute": "pitch"})
    return Mapping(
        path=path,
        raw=spec,
        hash="sha256:" + hashlib.sha256(canonical + extra_bytes).hexdigest(),
        control_rate_hz=spec.get("control_rate_hz"),
        values=spec.get("values", "physical"),
        time_source=time.get("source", "bag"),
        time_field=time.get("field"),
        time_factor_ns=TIME_UNITS[time.get("unit", "s")],
        types=tuple((t["name"], str((path.parent / t["file"]))) for t in spec.get("types", [])),
        split=split,
        split_topic=episodes.get("topic"),
        split_field=episodes.get("field"),
        gap_s=episodes.get("gap_s"),
        flags=tuple(episodes.get("flags", ())),
        min_steps=int(episodes.get("min_steps", 2)),
        global_signals={k: _signal(v, f"global.{k}") for k, v in spec["global"].items()},
        nodes=nodes,
        joint_topic=joint_topic,
        joint_zero=spec["joints"].get("zero", "rest"),
        joint_ignore=tuple(spec["joints"].get("ignore", ())),
        action_topic=action_topic,
        action_kind=spec["action"].get("kind", "normalised"),
        action_ignore=tuple(spec["action"].get("ignore", ())),
        reward=None if "compute" in reward else _signal(reward, "reward"),
        terminated=None if "compute" in terminated else _signal(terminated, "terminated"),
        robot=dict(spec.get("robot", {})),
        action_kp=float(spec["action"].get("kp", 0.0)),
        action_kd=float(spec["action"].get("kd", 0.0)),
        allow_out_of_range=bool(spec["joints"].get("allow_out_of_range", False)),
    )


def load_mapping(path: str | Path) -> Mapping:
    """Read and validate a mapping file; raise ImportDataError naming the file and field."""
    path = Path(path)
    spec = read_yaml(path, "mapping file", ImportDataError)
    if not isinstance(spec, dict):
        raise ImportDataError(f"{path}: a mapping file must hold a YAML mapping (key: value)")
    extra = b""
    for t in spec.get("types", []) if isinstance(spec.get("types"), list) else []:
        msg_path = path.parent / str(t.get("file", ""))
        try:
            extra += msg_path.read_bytes()
        except OSError as exc:
            raise ImportDataError(f"{path}: types: cannot read message file {msg_path}: {exc.strerror}") from None
    return parse_mapping(spec, path, extra)
