"""The checks `verify` has written to a store, and which of them `propose` shows.

A finished check is `<store>/verify/<id>.json` (sgmorph.design.verify writes it). `propose`
shows the newest check of a proposal set made by the same generalist with the same search
settings: a check of the user's own `--design` values, or of proposals searched otherwise,
says nothing about the advice it prints.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

VERIFY_DIR = "verify"
"""Folder of a store that holds its checks: <id>.json per check, jobs/ for the trainings."""


def latest_verify(store: Any, model_id: str | None, search: dict[str, Any] | None) -> dict[str, Any] | None:
    """The newest finished check in the store of a proposal set scored by `model_id` and searched
    with the settings `search` (SearchSettings.to_json()), if any."""
    folder = Path(store.root) / VERIFY_DIR
    if model_id is None or not folder.is_dir():
        return None
    found = []
    for path in folder.glob("v*.json"):
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if (isinstance(data, dict) and data.get("model_id") == model_id and data.get("proposal_set") is not None
                and data.get("search") == search):
            found.append((path.stat().st_mtime, data))
    return max(found, key=lambda t: t[0])[1] if found else None
