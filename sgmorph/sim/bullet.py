"""pybullet, imported without the build banner it prints to stderr (it would break one-line errors)."""

from __future__ import annotations

import os
import sys


def _import_quietly():  # type: ignore[no-untyped-def]
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pybullet = _import_quietly()
