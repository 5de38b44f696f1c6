"""Registered checkpoints as `store validate` sees them: present, complete, and with the
sha256 of each of their files as recorded when they were registered.

A models row names its checkpoint by `path` (relative to the store root, or absolute).
`Store.register_model` records `checkpoint_sha256` ({file name: hex digest}) in the row's
`extra` when the path exists; rows registered before that have none, and validate says so.
Only hashlib and safetensors' header parser are used here: the store never imports torch.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safetensors import SafetensorError, safe_open

from sgmorph.store.files import file_sha256

HASH_KEY = "checkpoint_sha256"


def checkpoint_sha256(path: Path) -> dict[str, str]:
    """{file name: sha256} of a checkpoint folder's files (or of a single checkpoint file)."""
    if path.is_file():
        return {path.name: file_sha256(path)}
    return {p.name: file_sha256(p) for p in sorted(path.iterdir()) if p.is_file()}


def check_checkpoint(root: Path, row: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(problems, notes) of one models row's checkpoint, each naming the model and the file."""
    model, path = row.get("model_id"), root / str(row.get("path"))
    where = f"model {model}"
    if not path.exists():
        return [f"{path}: checkpoint of {where} is missing"], []
    try:
        recorded = json.loads(row.get("extra") or "{}").get(HASH_KEY)
    except (json.JSONDecodeError, AttributeError):
        recorded = None
    problems: list[str] = []
    if path.is_dir():
        for name in ("model.json", "weights.safetensors"):
            if not (path / name).is_file():
                problems.append(f"{path / name}: file of the checkpoint of {where} is missing")
        if not problems:
            problems += _check_weights(path / "weights.safetensors", where)
    if problems:
        return problems, []
    if not isinstance(recorded, dict):
        return [], [f"{path}: {where} was registered without a hash (older sgmorph): its files are present "
                    "and complete, changes to them cannot be detected"]
    now = checkpoint_sha256(path)
    for name, digest in sorted(recorded.items()):
        file = path / name if path.is_dir() else path
        if name not in now:
            problems.append(f"{file}: file of the checkpoint of {where} is missing")
        elif now[name] != digest:
            problems.append(f"{file}: sha256 differs from the one recorded when {where} was registered "
                            "(the file is damaged or was replaced)")
    return problems, []


def _check_weights(path: Path, where: str) -> list[str]:
    """A problem if the safetensors header does not describe the whole file (cut short, say)."""
    try:
        with safe_open(str(path), framework="numpy"):
            return []
    except (SafetensorError, OSError) as exc:
        return [f"{path}: weights of {where} are incomplete or damaged ({str(exc).strip().splitlines()[0]})"]
