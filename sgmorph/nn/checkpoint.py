"""Checkpoints that never execute code on load: safetensors weights + a JSON description.

A checkpoint is a folder::

    weights.safetensors   every tensor (weights, targets, optimiser state), by name
    model.json            {"format": "sgmorph-checkpoint/1", "kind": ..., "config": ..., ...}

Loading reads model.json with `json` and the weights with `safetensors`, which parses a
JSON header and raw buffers only; a file that is not a safetensors file (a pickle, for
instance, which could run code when unpickled) is refused with CheckpointError.
The folder is written under a temporary name and renamed into place when complete.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from sgmorph.errors import SgmorphError
from sgmorph.userfiles import read_json

FORMAT = "sgmorph-checkpoint/1"
WEIGHTS = "weights.safetensors"
META = "model.json"


class CheckpointError(SgmorphError):
    """A checkpoint folder is missing, unreadable, or not in our format."""


def save_checkpoint(folder: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    """Write tensors and meta to `folder` atomically (refuses to overwrite); return the folder."""
    folder = Path(folder)
    if folder.exists():
        raise CheckpointError(f"{folder}: a checkpoint of this name exists already")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.parent / f".tmp-{folder.name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp / WEIGHTS))
        (tmp / META).write_text(json.dumps({"format": FORMAT, **meta}, indent=2, sort_keys=True, default=str))
        for name in (WEIGHTS, META):
            with open(tmp / name, "rb") as f:
                os.fsync(f.fileno())
        os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def load_meta(folder: str | Path) -> dict[str, Any]:
    """The model.json of a checkpoint folder (format checked)."""
    path = Path(folder) / META
    meta = read_json(path, "checkpoint description", CheckpointError)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an sgmorph checkpoint (expected format {FORMAT!r})")
    return meta


def load_checkpoint(folder: str | Path, device: torch.device | str = "cpu") -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors, meta) of a checkpoint folder, the tensors on `device` (weights are saved from
    the CPU, so a checkpoint written on any device loads on any other); never unpickles anything."""
    meta = load_meta(folder)
    path = Path(folder) / WEIGHTS
    if not path.is_file():
        raise CheckpointError(f"{path}: weights file missing")
    try:
        tensors = load_file(str(path), device=str(device))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(
            f"{path}: not a safetensors file ({exc}); refusing to load it (only safetensors weights are read)"
        ) from None
    return tensors, meta
