"""The command line of a benchmark: one option per keyword, `--name-with-dashes`, of its
default's type (a bool default: a flag that sets it; an int default: a count, 1 or more)."""

from __future__ import annotations

import argparse


def count(text: str) -> int:
    """A whole number of at least 1: every number of runs, updates, threads or items a
    benchmark takes (argparse turns the error into its one-line usage error, exit 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, not {value}")
    return value


def counts(text: str) -> list[int]:
    """A comma-separated list of counts ("1024,2048")."""
    return [count(part) for part in text.split(",")]


def arguments(doc: str, **defaults: int | float | str) -> argparse.Namespace:
    """Parse sys.argv for the benchmark whose module docstring is `doc` (its first line is the
    description of --help)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    for name, default in defaults.items():
        flag = "--" + name.replace("_", "-")
        if isinstance(default, bool):
            parser.add_argument(flag, action="store_true", default=default)
        elif isinstance(default, int):
            parser.add_argument(flag, type=count, default=default)
        else:
            parser.add_argument(flag, type=type(default), default=default)
    return parser.parse_args()
