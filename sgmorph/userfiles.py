"""The user's files (learning configs, import mappings, family files, checkpoint descriptions),
read with an error that names the file and the place, so that every such file fails the same way."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sgmorph.errors import SgmorphError


def read_yaml(path: Path, what: str, error: type[SgmorphError]) -> Any:
    """The parsed content of a YAML file (JSON is YAML too); `error` with the file and, for a
    syntax error, its line and column, when it cannot be read or parsed. `what` names the file
    in the message ("config file")."""
    import yaml  # here, not at the top: `sgmorph envs` reads JSON family files only

    text = _read_text(path, what, error)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise error(f"{path}: not valid JSON/YAML{where}: {getattr(exc, 'problem', None) or exc}") from None


def read_json(path: Path, what: str, error: type[SgmorphError]) -> Any:
    """The parsed content of a JSON file; `error` with the file and, for a syntax error, its
    line and column, when it cannot be read or parsed."""
    text = _read_text(path, what, error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from None


def _read_text(path: Path, what: str, error: type[SgmorphError]) -> str:
    """The file's text as UTF-8; `error` naming the file when it cannot be read or is not text."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: {what} is not UTF-8 text (byte {exc.start})") from None
