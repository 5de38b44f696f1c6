"""docs/method.md names the function of each equation: every name it gives must exist."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "method.md"


def resolve(name: str) -> object:
    """The object a dotted name denotes: the longest importable module prefix, then attributes."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


def test_every_function_named_in_method_md_exists() -> None:
    names = sorted(set(re.findall(r"`(sgmorph\.[A-Za-z_][\w.]*)`", DOC.read_text(encoding="utf-8"))))
    assert len(names) > 30  # the doc really lists the code
    missing = []
    for name in names:
        try:
            obj = resolve(name)
        except (AttributeError, ModuleNotFoundError):
            missing.append(name)
            continue
        assert callable(obj), f"{name} is not a function or class"
    assert not missing, f"docs/method.md names what does not exist: {missing}"
