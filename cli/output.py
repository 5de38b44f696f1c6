"""What the commands print: the consoles, JSON for scripts, progress bars and the device line."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from pathlib import Path
from typing import Any, Iterator

from rich.console import Console
from rich.progress import Progress, ProgressColumn

console = Console()
err_console = Console(stderr=True)


def print_json(data: Any) -> None:
    """JSON to stdout, nothing else on the line (for scripts). NaN and infinities, which standard
    JSON has no words for, are written as null."""
    sys.stdout.write(json.dumps(_finite(data), indent=2, default=_json_default, allow_nan=False) + "\n")


def _finite(value: Any) -> Any:
    """`value` with every non-finite float (numpy's too) replaced by None."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()  # numpy arrays and scalars
        return _finite(value) if isinstance(value, (list, tuple, float)) else value
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot serialise {type(value).__name__}")


@contextlib.contextmanager
def progress(*columns: ProgressColumn | str, hidden: bool = False) -> Iterator[Progress]:
    """A rich progress bar on stderr. It is erased when hidden (--json) and when the command
    fails, so that an error stays one line."""
    bar = Progress(*columns, console=err_console, transient=hidden, disable=hidden)
    with bar:
        try:
            yield bar
        except BaseException:
            for task in bar.tasks:
                bar.update(task.id, visible=False)
            bar.live.transient = True
            bar.live.stop()
            bar.disable = True  # stop() on leaving the block would print an empty line
            raise


def device_line(device: Any) -> str:
    """How a command names the device it computed on ("device: cpu", "device: cuda:0 (<the GPU's name>)")."""
    from sgmorph.nn.device import describe_device

    return f"device: {describe_device(device)}"


def print_device(device: Any) -> None:
    """The device line on stderr, once the work is done (so that --json stdout stays JSON and an
    error stays one line)."""
    err_console.print(device_line(device), highlight=False, soft_wrap=True)
