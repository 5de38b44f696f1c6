"""The user's YAML files (learning configs, import mappings), read with an error that names the
file and the place, so that every such file fails the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from sgmorph.errors import SgmorphError


def read_yaml(path: Path, what: str, error: type[SgmorphError]) -> Any:
    """The parsed content of a YAML file (JSON is YAML too); `error` with the file and, for a
    syntax error, its line and column, when it cannot be read or parsed. `what` names the file
    in the message ("config file")."""
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise error(f"{path}: not valid JSON/YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
