"""What the commands print: the consoles, JSON for scripts, progress bars and the device line."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from pathlib import Path
from typing import Any, Iterator

from rich.console import Console
from rich.table import Table
from rich.text import Text
from rich.progress import Progress, ProgressColumn

console = Console()
err_console = Console(stderr=True)


ID_HEADERS = frozenset({"model", "parent", "set", "batch", "run", "family", "morphology", "proposal_set"})
"""Columns whose values a user copies into another command (`--model`, `--proposals`, `--where`):
never cut. So is every column whose header ends in `_id`."""


def is_id(header: str) -> bool:
    return header in ID_HEADERS or header.endswith("_id")


def fitted_table(headers: list[str], rows: list[list[str | tuple[str, str]]], width: int, title: str | None = None,
                 justify: dict[str, str] | None = None) -> Table:
    """A table of plain-text cells (or (text, style) pairs) that fits `width` columns: every header
    whole on one line and every id (is_id) whole. Descriptive cells are cut short with an
    ellipsis (lists first, then the widest) down to their header's width and the cell padding
    is dropped; where that is not enough, whole columns are left out from the right (callers
    put the columns that matter most first; the first id column always stays) and named in
    the caption. `--json` is where everything is shown whole."""
    texts = [[c if isinstance(c, str) else c[0] for c in row] for row in rows]
    natural = [max([len(h), *(len(r[k]) for r in texts)]) for k, h in enumerate(headers)]
    least = [natural[k] if is_id(h) else len(h) for k, h in enumerate(headers)]
    shown = list(range(len(headers)))

    def fits(pad: int) -> bool:
        return sum(least[k] for k in shown) + len(shown) * (1 + 2 * pad) + 1 <= width

    first = next((k for k in shown if is_id(headers[k])), 0)
    while len(shown) > 1 and not fits(0):
        shown.remove(next(k for k in reversed(shown) if k != first))
    whole = sum(natural[k] for k in shown)
    # the cell padding goes where that saves a cut, else only where the least widths need it
    pad = 0 if whole + len(shown) * 3 + 1 > width >= whole + len(shown) + 1 else int(fits(1))
    widths, budget = {k: natural[k] for k in shown}, width - (len(shown) * (1 + 2 * pad) + 1)
    lists = {k: any(r[k].startswith("[") for r in texts) for k in shown}  # cut before numbers
    while sum(widths.values()) > budget:
        slack = {k: widths[k] - least[k] for k in shown}
        widest = max(shown, key=lambda k: (slack[k] > 0, lists[k] and slack[k] > 0, widths[k]))
        if slack[widest] <= 0:
            break  # one id wider than the terminal: the terminal crops it
        widths[widest] -= 1
    hidden = [headers[k] for k in range(len(headers)) if k not in shown]
    caption = f"not shown in {width} columns: {', '.join(hidden)} (--json has every column)" if hidden else None
    table = Table(title=title, title_justify="left", padding=(0, pad), caption=caption, caption_justify="left")
    for k in shown:
        table.add_column(headers[k], width=widths[k], no_wrap=True, overflow="ellipsis",
                         justify=(justify or {}).get(headers[k], "left"))  # type: ignore[arg-type]
    for row in rows:
        table.add_row(*(Text(c) if isinstance(c, str) else Text(c[0], style=c[1]) for c in (row[k] for k in shown)))
    return table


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
