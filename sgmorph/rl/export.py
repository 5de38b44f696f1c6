"""A stored specialist as an ONNX policy for the robot's computer (`sgmorph export`).

The ONNX graph is the specialist's actor evaluated deterministically, a = tanh(mean(s)):
Gemm + Relu per hidden layer, a last Gemm, the first N outputs (the means), Tanh. It is
written with the `onnx` package's helper API rather than torch.onnx: torch 2.13's exporter
needs onnxscript as well, and the graph has four kinds of node (Gemm, Relu, Slice, Tanh).
Input "observation" [batch, 5 + 2N] float32, output "action" [batch, N] in [-1, 1].

Beside it, a sidecar JSON says how to build the observation from the robot's sensors, how to
turn the action into joint torques, and which robot (G, ξ) the policy was trained for.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sgmorph.errors import SgmorphError
from sgmorph.morphology import Morphology, find_family
from sgmorph.morphology.task import CONTROL_DT, GLOBAL_SCALE, JOINT_VELOCITY_SCALE
from sgmorph.outputs import OutputError, new_file, write_atomic, write_text_atomic
from sgmorph.rl.models import load_specialist, model_folder
from sgmorph.rl.sac import Specialist
from sgmorph.rl.specialist_policy import specialist_record
from sgmorph.store import Store

OPSET = 17
"""ONNX operator set of the exported graph (onnxruntime >= 1.13 and most robot runtimes)."""
IR_VERSION = 8
"""ONNX file format version that goes with opset 17."""
SIDECAR_FORMAT = "sgmorph-onnx-policy/1"


class ExportError(SgmorphError):
    """A model cannot be exported: the onnx package is missing."""


def _onnx() -> Any:
    try:
        import onnx
    except ImportError:
        raise ExportError("export --format onnx needs the onnx package: pip install 'sgmorph[onnx]'") from None
    return onnx


def actor_graph(specialist: Specialist, name: str) -> Any:
    """The ONNX ModelProto of a = tanh(mean(s)) for the specialist's actor (weights in float32)."""
    onnx = _onnx()
    from onnx import TensorProto, helper, numpy_helper

    n = specialist.action_dim
    nodes, inits = [], []
    x = "observation"
    layers = list(specialist.actor.layers)
    for k, layer in enumerate(layers):
        w = layer.weight.detach().to(torch.float32).numpy()
        b = layer.bias.detach().to(torch.float32).numpy()
        inits += [numpy_helper.from_array(w, f"layer{k}.weight"), numpy_helper.from_array(b, f"layer{k}.bias")]
        y = f"layer{k}.out"
        nodes.append(helper.make_node("Gemm", [x, f"layer{k}.weight", f"layer{k}.bias"], [y], transB=1))
        if k < len(layers) - 1:
            nodes.append(helper.make_node("Relu", [y], [f"layer{k}.relu"]))
            y = f"layer{k}.relu"
        x = y
    inits += [numpy_helper.from_array(np.array(v, dtype=np.int64), name) for v, name in
              (([0], "mean.starts"), ([n], "mean.ends"), ([1], "mean.axes"))]
    nodes.append(helper.make_node("Slice", [x, "mean.starts", "mean.ends", "mean.axes"], ["mean"]))
    nodes.append(helper.make_node("Tanh", ["mean"], ["action"]))
    graph = helper.make_graph(
        nodes, name,
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["batch", specialist.obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", n])],
        inits,
    )
    model = helper.make_model(graph, producer_name="sgmorph", opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = IR_VERSION
    onnx.checker.check_model(model)
    return model


def observation_layout(morphology: Morphology) -> list[dict[str, Any]]:
    """One entry per observation element: its index, name, the raw quantity and the scale it is
    multiplied by (observation = scale * raw): the scales of global_state and node_states
    (sgmorph.morphology.task), which build the env's observation."""
    layout = list(zip(
        ("torso.height", "torso.x_velocity", "torso.pitch", "torso.pitch_rate", "torso.z_velocity"),
        ("torso height minus its start height (m)", "torso velocity along x, forward (m/s)",
         "torso pitch about y (rad)", "torso pitch rate (rad/s)", "torso velocity along z, up (m/s)"),
        GLOBAL_SCALE.tolist(),
    ))
    motor_range = float(morphology.motor["range"])
    for node in morphology.graph.nodes:
        layout += [(f"{node}.position", f"{node} joint angle from its rest angle (rad)", 1.0 / motor_range),
                   (f"{node}.velocity", f"{node} joint velocity (rad/s)", JOINT_VELOCITY_SCALE)]
    return [{"index": i, "name": name, "raw": raw, "scale": scale} for i, (name, raw, scale) in enumerate(layout)]


def sidecar(morphology: Morphology, design: np.ndarray, model_id: str, onnx_file: Path,
            digest: str) -> dict[str, Any]:
    """The sidecar JSON: the robot, the observation layout and normalisation, the action scaling."""
    from sgmorph.sim.builder import limbs_for_design
    from sgmorph.sim.env import MorphEnv

    motor = morphology.motor
    env = MorphEnv(morphology, design)  # the start height and observation size are the env's
    try:
        start_height = float(env.start_height)
        observation_size = int(env.observation_space.shape[0])
    finally:
        env.close()
    limbs = limbs_for_design(morphology, design)
    return {
        "format": SIDECAR_FORMAT,
        "model_id": model_id,
        "onnx": {"file": onnx_file.name, "sha256": digest, "opset": OPSET, "input": "observation",
                 "output": "action", "deterministic": True},
        "family": morphology.family,
        "morphology": morphology.id,
        "design": [float(v) for v in design],
        "params": morphology.design_space.as_dict(design),
        "control_dt": CONTROL_DT,
        "observation": {
            "size": observation_size,
            "formula": "observation[i] = scale[i] * raw[i], float32; raw quantities in SI units",
            "start_height": start_height,
            "layout": observation_layout(morphology),
        },
        "action": {
            "size": morphology.dof,
            "range": [-1.0, 1.0],
            "formula": "torque[i] = max_torque * clip(action[i], -1, 1) - stiffness * (q[i] + control_dt * qdot[i]), "
                       "q[i] the joint angle from its rest angle (rad), held for one control step",
            "max_torque": float(motor["max_torque"]),
            "stiffness": float(motor["stiffness"]),
            "damping": float(motor["damping"]),
            "motor_range": float(motor["range"]),
            "nodes": [{"index": i, "node": node, "parent": None if parent < 0 else morphology.graph.nodes[parent],
                       "rest_angle": limb.rest_angle, "length": limb.length}
                      for i, (node, parent, limb) in enumerate(zip(morphology.graph.nodes, morphology.graph.parents, limbs))],
        },
    }


def sidecar_path(onnx_path: Path) -> Path:
    """The sidecar JSON beside an ONNX file: policy.onnx -> policy.json."""
    return onnx_path.with_suffix(".json")


def export_onnx(store: Store, model_id: str, path: str | Path | None = None, force: bool = False) -> dict[str, Any]:
    """Write the specialist `model_id` as an ONNX policy (default `<model_id>.onnx`) and its
    sidecar JSON, into an existing folder, replacing files there only with `force`
    (outputs.new_file); return {"model_id", "onnx", "sidecar", "family", "morphology", "design"}."""
    _onnx()
    target = Path(path) if path is not None else Path(f"{model_id}.onnx")
    if target.suffix.lower() != ".onnx":
        raise OutputError(f"{target}: an ONNX policy's file name must end in .onnx")
    new_file(target, force)
    new_file(sidecar_path(target), force)
    record = specialist_record(store, model_id)
    specialist, meta = load_specialist(model_folder(store, record))
    morphology = find_family(meta["family"], store).morphology(meta["morphology"])
    design = morphology.validate_design(meta["design"])
    data = actor_graph(specialist, model_id).SerializeToString()
    written = write_atomic(target, lambda tmp: tmp.write_bytes(data))
    side = sidecar(morphology, design, model_id, written, hashlib.sha256(data).hexdigest())
    side_file = write_text_atomic(sidecar_path(written), json.dumps(side, indent=2) + "\n")
    return {"model_id": model_id, "onnx": str(written), "sidecar": str(side_file), "family": morphology.family,
            "morphology": morphology.id, "design": side["design"]}
