"""A store's own settings, chosen by the lab that owns it: `<root>/settings.json`
(docs/store.md, "Provenance and purpose"). Today one: how much of where a batch came from its
provenance records (PROVENANCE_LEVELS)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sgmorph.errors import StoreError
from sgmorph.outputs import write_text_atomic

SETTINGS = "settings.json"
PROVENANCE_LEVELS = ("full", "private")
"""full: the host's name and the whole command line; private: the host's name as a hash and
every path cut to its file name (what a store shared with other labs should carry)."""
DEFAULTS: dict[str, Any] = {"provenance": "full"}


def read_settings(root: Path) -> dict[str, Any]:
    """The settings of the store at `root` (DEFAULTS where it sets none); StoreError for a
    settings file that cannot be read or holds an unknown value."""
    path = root / SETTINGS
    if not path.is_file():
        return dict(DEFAULTS)
    try:
        given = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(given, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: not a readable settings file ({exc})") from None
    settings = {**DEFAULTS, **given}
    if settings["provenance"] not in PROVENANCE_LEVELS:
        raise StoreError(f"{path}: provenance must be one of {', '.join(PROVENANCE_LEVELS)}, "
                         f"got {settings['provenance']!r}")
    return settings


def change_settings(root: Path, provenance: str | None = None) -> dict[str, Any]:
    """Set what is given (None: keep) and return the settings; StoreError for an unknown value."""
    settings = read_settings(root)
    if provenance is not None:
        if provenance not in PROVENANCE_LEVELS:
            raise StoreError(f"provenance must be one of {', '.join(PROVENANCE_LEVELS)}, got {provenance!r}")
        settings["provenance"] = provenance
        write_text_atomic(root / SETTINGS, json.dumps(settings, indent=1, sort_keys=True) + "\n")
    return settings
