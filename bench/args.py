"""The command line of a benchmark: one option per keyword, `--name-with-dashes`, of its
default's type (a bool default: a flag that sets it)."""

from __future__ import annotations

import argparse


def arguments(doc: str, **defaults: int | float | str) -> argparse.Namespace:
    """Parse sys.argv for the benchmark whose module docstring is `doc` (its first line is the
    description of --help)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    for name, default in defaults.items():
        flag = "--" + name.replace("_", "-")
        if isinstance(default, bool):
            parser.add_argument(flag, action="store_true", default=default)
        else:
            parser.add_argument(flag, type=type(default), default=default)
    return parser.parse_args()
