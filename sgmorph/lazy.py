"""Package attributes imported when first asked for (PEP 562), so that importing one light
submodule of a package (the CLI's option tables, constants) does not import all of it."""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable


def lazy_exports(package: str, exports: dict[str, str]) -> Callable[[str], Any]:
    """A module-level `__getattr__` for `package`: attribute `name` is `exports[name]`'s (a
    submodule of `package`) attribute of that name, imported at the first access and then kept
    in the package's namespace."""

    def __getattr__(name: str) -> Any:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{exports[name]}"), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
