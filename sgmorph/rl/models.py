"""Generalist and specialist checkpoints in the store: `<store>/models/<model_id>/`, registered
in the store's `models` view with the config, the morphologies trained on and the snapshot."""

from __future__ import annotations

import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sgmorph.config import GraphSACConfig, LearningConfig
from sgmorph.morphology import Morphology, design_id
from sgmorph.nn.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from sgmorph.nn.device import CPU, describe_device
from sgmorph.rl.graph_sac import Generalist, input_layout
from sgmorph.rl.sac import Specialist
from sgmorph.store import Store

MODELS_DIR = "checkpoints"
"""Checkpoint folders live here under the store root (the `models/` folder holds the registry table)."""


def new_model_id(kind: str, family: str) -> str:
    """A unique, sortable, readable id: kind-family-UTC time-random."""
    return f"{kind}-{family}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{uuid.uuid4().hex[:6]}"


def save_model(
    store: Store,
    kind: str,
    model: Generalist | Specialist,
    meta: dict[str, Any],
    config: LearningConfig,
    metrics: dict[str, float] | None = None,
) -> str:
    """Write the checkpoint folder and register it in the store; return its model id.

    meta["store_snapshot"] should be the snapshot taken when the training data was read. The
    device the model was trained on is recorded (model.json and the registry's `extra`).
    """
    family = meta["family"]
    model_id = new_model_id(kind, family)
    rel = Path(MODELS_DIR) / model_id
    snapshot = meta.get("store_snapshot") or store.snapshot()
    full = {
        "model_id": model_id,
        "kind": kind,
        "config": config.to_dict(),
        "store_snapshot": snapshot,
        "shapes": model.describe(),
        "metrics": metrics or {},
        "device": describe_device(model.device),
        **meta,
    }
    save_checkpoint(store.root / rel, model.tensors(), full)
    record = {
        "model_id": model_id,
        "kind": kind,
        "path": str(rel),
        "family": family,
        "morphology": meta.get("morphology"),
        "design_id": meta.get("design_id"),
        "snapshot": snapshot,
        "metrics": metrics or {},
        "config": config.to_dict(),
        "morphologies": meta.get("morphologies", []),
        "device": full["device"],
    }
    if meta.get("interrupted"):  # stopped by Ctrl-C (train-generalist): in the record's `extra`
        record["interrupted"] = True
    store.register_model(record)
    return model_id


def load_generalist(
    folder: str | Path, config: GraphSACConfig | None = None, morphology: Morphology | None = None,
    device: torch.device = CPU,
) -> tuple[Generalist, dict[str, Any]]:
    """A Generalist (with optimiser state, ready to resume) and its model.json; built with
    `config` instead of the recorded one if given (a resumed run's learning rates, say).

    With `morphology` it is loaded to evaluate that morphology's designs (the advisor):
    CheckpointError unless it takes the morphology's design values per node, and its
    networks are in evaluation mode. It is loaded onto `device`, whichever device saved it."""
    tensors, meta = load_checkpoint(folder, device)
    if meta.get("kind") != "generalist":
        raise CheckpointError(f"{folder}: is a {meta.get('kind')} checkpoint, not a generalist")
    params_per_node = int(meta["shapes"]["params_per_node"])
    recorded = meta["shapes"].get("input_layout")
    if recorded != input_layout(params_per_node):
        why = "without an input layout (before the body-layout inputs)" if recorded is None else "with other inputs"
        raise CheckpointError(
            f"generalist {meta.get('model_id', folder)} was saved {why}; this version cannot read it: "
            "retrain it (sgmorph train-generalist)"
        )
    if morphology is not None and params_per_node != morphology.design_space.params_per_node:
        raise CheckpointError(
            f"generalist {meta.get('model_id', folder)} takes {params_per_node} design values per node, "
            f"{morphology.family} has {morphology.design_space.params_per_node}"
        )
    gen = Generalist(params_per_node, config or LearningConfig.from_dict(meta["config"]).graph_sac, device)
    _load(gen, tensors, folder)
    if morphology is not None:
        gen.actor.eval()
        gen.critic.eval()
        if gen.design_head is not None:
            gen.design_head.eval()
    return gen, meta


def _load(model: Generalist | Specialist, tensors: dict[str, Any], folder: str | Path) -> None:
    """model.load_tensors, with weights of other shapes than the config's as one line."""
    try:
        model.load_tensors(tensors)
    except RuntimeError as exc:  # load_state_dict: size mismatch, missing or unexpected keys
        detail = str(exc).strip().splitlines()[-1].strip()
        raise CheckpointError(f"{folder}: the weights do not fit the recorded config ({detail})") from None


def load_specialist(folder: str | Path, device: torch.device = CPU) -> tuple[Specialist, dict[str, Any]]:
    """A Specialist (with optimiser state) on `device`, whichever device saved it, and its model.json."""
    tensors, meta = load_checkpoint(folder, device)
    if meta.get("kind") != "specialist":
        raise CheckpointError(f"{folder}: is a {meta.get('kind')} checkpoint, not a specialist")
    config = LearningConfig.from_dict(meta["config"])
    spec = Specialist(int(meta["shapes"]["obs_dim"]), int(meta["shapes"]["action_dim"]), config.sac, device)
    _load(spec, tensors, folder)
    return spec, meta


def find_model(store: Store, kind: str, family: str, model_id: str | None = None,
               morphology: Morphology | None = None, design: np.ndarray | None = None) -> dict[str, Any]:
    """The registry record of `model_id`, or the newest `kind` model of the family (and
    morphology/design if given); CheckpointError when there is none."""
    rows = [r for r in store.models() if r["kind"] == kind and r["family"] == family]
    if model_id is not None:
        rows = [r for r in store.models() if r["model_id"] == model_id]
        if not rows:
            raise CheckpointError(f"no model {model_id!r} in the store {store.root}")
        return rows[-1]
    if morphology is not None:
        rows = [r for r in rows if r["morphology"] == morphology.id]
    if design is not None:
        rows = [r for r in rows if r["design_id"] == design_id(design)]
    if not rows:
        hint = "run `sgmorph train-generalist` first" if kind == "generalist" else "run `sgmorph distill` first"
        raise CheckpointError(f"no {kind} model for family {family!r} in the store {store.root}; {hint}")
    return rows[-1]


def model_folder(store: Store, record: dict[str, Any]) -> Path:
    """The checkpoint folder of a registry record (paths are relative to the store root)."""
    path = Path(record["path"])
    return path if path.is_absolute() else store.root / path

