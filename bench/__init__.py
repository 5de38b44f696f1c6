"""Benchmarks, each run as `python -m bench.NAME` (docs/benchmarks.md).

An error a user can cause (sgmorph.errors.SgmorphError, such as a bad SGMORPH_CPU_LINEAR)
ends a benchmark as it ends a CLI command: its message on one line, exit status 1. Any other
exception keeps its traceback."""

from __future__ import annotations

import sys
from types import TracebackType

from sgmorph.errors import SgmorphError


def _one_line(kind: type[BaseException], exc: BaseException, tb: TracebackType | None) -> None:
    if isinstance(exc, SgmorphError):
        print(f"error: {exc}", file=sys.stderr)  # the interpreter still exits 1
    else:
        sys.__excepthook__(kind, exc, tb)


sys.excepthook = _one_line
