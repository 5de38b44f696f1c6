"""Helpers shared by the CLI commands: store path, output, error handling."""

from __future__ import annotations

import ast
import contextlib
import copy
import dataclasses
import functools
import inspect
import json
import math
import os
import sys
import textwrap
import typing
from pathlib import Path
from typing import Any, Callable, Iterator, NoReturn, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import Progress, ProgressColumn
from rich.table import Table
from rich.text import Text
from typer._click.core import Command as ClickCommand
from typer._click.core import Context
from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError  # typer vendors click (>= 0.29)
from typer.core import TyperGroup, TyperOption

from sgmorph import interrupts
from sgmorph.errors import SgmorphError
from sgmorph.outputs import check_folder

console = Console()
err_console = Console(stderr=True)

DEBUG = {"on": False}
"""Set by the global --debug flag: show tracebacks instead of one-line errors."""

StoreOption = typer.Option(None, "--store", help="Store root (default: $SGMORPH_STORE or ./sgmorph-store).")
JsonOption = typer.Option(False, "--json", help="Print JSON instead of a table.")
ThreadsOption = typer.Option(None, "--threads", min=0, show_default=False,
                             help="torch threads (default: the config's num_threads, else 1; "
                                  "0: torch's default, all cores).")
DeviceOption = typer.Option("auto", "--device", help="Where the networks compute: auto (the first CUDA GPU torch "
                            "sees, else the CPU), cpu, cuda or cuda:N.")


Command = TypeVar("Command", bound=Callable[..., Any])


def store_path(store: Path | None, write: bool = False) -> Path:
    """The store root: --store, else $SGMORPH_STORE, else ./sgmorph-store (DESIGN.md), checked
    before any work (one line, exit 1): a folder we can read (`write`: and write) in, or a
    missing one that can be created."""
    root = store if store is not None else Path(os.environ.get("SGMORPH_STORE", "sgmorph-store"))
    return run(lambda: check_folder(root, "store", write))


def checked_folder(path: Path, what: str, write: bool = False) -> Path:
    """An output or input folder (--runs, --out), checked like the store root (store_path)."""
    return run(lambda: check_folder(path, what, write))


def fail(message: str) -> NoReturn:
    """Print one line to stderr and exit with status 1."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)  # '[ray]' is text
    raise typer.Exit(1)


class OneLineErrors(TyperGroup):
    """The command group: a usage error (a bad option or argument) is one line on stderr, like
    every other bad input, with exit status 2 (DESIGN.md); typer's own handler draws a box.
    Its help shows flags as flags and `--debug` in every command's help (tidy_help).
    Every float option of every command refuses NaN and infinity (finite_floats)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        tidy_help(self, next((p for p in self.params if p.name == "debug"), None))
        finite_floats(self)

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> NoReturn:
        interrupts.install()  # a second Ctrl-C aborts the first one's clean-up at once
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except NoArgsIsHelpError as exc:  # a bare `sgmorph` or `sgmorph store`: the help, as before
            exc.show()
            sys.exit(exc.exit_code)
        except ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            where = f"{ctx.command_path}: " if ctx is not None else ""
            err_console.print(f"[bold red]error:[/] {where}{exc.format_message()}", highlight=False, soft_wrap=True)
            sys.exit(exc.exit_code)  # 2 for usage errors
        except typer.Abort:
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)  # an Exit(code) comes back as its code

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        """`--debug` belongs to `sgmorph` itself, but is also taken after the command
        (`sgmorph collect ... --debug`), where users add it to a command that failed: it is
        moved in front, unless it follows a `--` that ends the options."""
        end = args.index("--") if "--" in args else len(args)
        if "--debug" in args[:end]:
            args = ["--debug", *(a for i, a in enumerate(args) if i >= end or a != "--debug")]
        return super().parse_args(ctx, args)


def tidy_help(command: ClickCommand, debug: Any | None) -> None:
    """Help of `command` and the commands below it: a flag (`--json`, `--help`) shows no value
    type (typer 0.29 shows `<bool>`, as if it took a value); every command below lists the
    global `--debug` (OneLineErrors.parse_args takes it there), as a copy that passes no value."""
    for param in [*command.params, command.get_help_option(Context(command))]:
        if isinstance(param, TyperOption) and param.is_flag and param.metavar is None:
            param.metavar = ""
    for sub in getattr(command, "commands", {}).values():
        if debug is not None and not any(p.name == "debug" for p in sub.params):
            flag = copy.copy(debug)
            flag.expose_value = False
            sub.params.append(flag)
        tidy_help(sub, debug)


def finite_floats(command: Any) -> None:
    """Make every float option of `command` and its subcommands (those from field_options too)
    a usage error for nan and inf: click's float type takes them, and they would then run as
    settings ("coadapt --gnn-prior nan" made a run "sgmorph+priornan")."""
    for sub in getattr(command, "commands", {}).values():
        finite_floats(sub)
    for param in command.params:
        descriptor = getattr(param, "type_descriptor", None)
        if descriptor is not None and _is_float(descriptor.annotation) and not getattr(param.callback, "finite", False):
            param.callback = _finite_callback(param.callback)


def _is_float(annotation: Any) -> bool:
    """float, float | None, list[float] and the like."""
    return annotation is float or float in typing.get_args(annotation)


def _finite_callback(then: Callable[..., Any] | None) -> Callable[..., Any]:
    def check(ctx: Any, param: Any, value: Any) -> Any:
        values = value if isinstance(value, (list, tuple)) else [value]
        bad = next((v for v in values if isinstance(v, float) and not math.isfinite(v)), None)
        if bad is not None:
            raise typer.BadParameter(f"must be a finite number, not {bad}", ctx=ctx, param=param)
        return then(ctx, param, value) if then is not None else value

    check.finite = True  # type: ignore[attr-defined]
    return check


def check_choice(value: str | None, allowed: tuple[str, ...], option: str) -> None:
    """A usage error (one line, exit 2) unless the option's value is one of `allowed` (None: not given)."""
    if value is not None and value not in allowed:
        raise typer.BadParameter(f"must be one of {', '.join(allowed)}, not {value!r}", param_hint=option)


def usage_error(message: str) -> NoReturn:
    """A usage error that no single option's value explains (e.g. options that need another): exit 2."""
    raise UsageError(message)


def fitted_table(headers: list[str], rows: list[list[str | tuple[str, str]]], width: int, title: str | None = None,
                 justify: dict[str, str] | None = None) -> Table:
    """A table of plain-text cells (or (text, style) pairs) that fits `width` columns: every header
    whole on one line, long cells cut short with an ellipsis (lists first, then the widest), and
    the cell padding dropped when the headers alone would not fit with it. `--json` is where
    long values are shown whole."""
    texts = [[c if isinstance(c, str) else c[0] for c in row] for row in rows]
    n = len(headers)
    natural = [max([len(h), *(len(r[k]) for r in texts)]) for k, h in enumerate(headers)]
    pad = 1 if sum(len(h) for h in headers) + n * 3 + 1 <= width else 0
    widths, budget = list(natural), width - (n * (1 + 2 * pad) + 1)
    lists = [any(r[k].startswith("[") for r in texts) for k in range(n)]  # cut before ids and numbers
    while sum(widths) > budget:
        slack = [w - len(h) for w, h in zip(widths, headers)]
        widest = max(range(n), key=lambda k: (slack[k] > 0, lists[k] and slack[k] > 0, widths[k]))
        if slack[widest] <= 0:
            break  # not even the headers fit: the terminal crops the table
        widths[widest] -= 1
    table = Table(title=title, title_justify="left", padding=(0, pad))
    for header, w in zip(headers, widths):
        table.add_column(header, width=w, no_wrap=True, overflow="ellipsis",
                         justify=(justify or {}).get(header, "left"))  # type: ignore[arg-type]
    for row in rows:
        table.add_row(*(Text(c) if isinstance(c, str) else Text(c[0], style=c[1]) for c in row))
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


DEFAULT_THREADS = 1
"""torch threads of a command without --threads. These networks are small, so a second thread
buys little on an idle machine and loses much beside a busy core (on the quiet 2-core Xeon
host 1 thread was within x1.65 of the best setting idle and within x1.01 beside a busy core:
docs/benchmarks.md, "Threads under load")."""


def set_threads(threads: int | None, config_threads: int = 0) -> None:
    """Give torch the threads of --threads, else of the config's num_threads (when above 0),
    else DEFAULT_THREADS; 0 keeps torch's default. Every command that runs torch calls
    this, once, before its work.

    More threads (--threads N) hold up under load because sgmorph_cli sets
    OMP_WAIT_POLICY=PASSIVE before torch loads OpenMP: with OpenMP's spinning default, 2
    threads beside a busy core were 7-9x slower than the best setting on the 2-core host,
    passive x1.0-1.2 (docs/benchmarks.md, "Threads under load")."""
    import torch

    chosen = threads if threads is not None else (config_threads or DEFAULT_THREADS)
    if chosen:
        torch.set_num_threads(chosen)


def use_device(setting: str) -> Any:
    """--device: the torch.device to compute on (sgmorph.nn.device.resolve_device). A word that
    is no device is a usage error (exit 2); a CUDA device torch does not see is one line and
    exit 1, before any work."""
    from sgmorph.nn.device import DeviceError, resolve_device

    try:
        return resolve_device(setting)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--device") from None
    except DeviceError as exc:
        fail(str(exc))


def device_line(device: Any) -> str:
    """How a command names the device it computed on ("device: cpu", "device: cuda:0 (<the GPU's name>)")."""
    from sgmorph.nn.device import describe_device

    return f"device: {describe_device(device)}"


def print_device(device: Any) -> None:
    """The device line on stderr, once the work is done (so that --json stdout stays JSON and an
    error stays one line)."""
    err_console.print(device_line(device), highlight=False, soft_wrap=True)


def run(action: Callable[[], Any]) -> Any:
    """Run a library call; turn our own errors into one line and exit 1 (traceback with --debug),
    and Ctrl-C into the line(s) saying what the run kept, exit 130."""
    try:
        return action()
    except SgmorphError as exc:
        if DEBUG["on"]:
            raise
        fail(str(exc))
    except KeyboardInterrupt as exc:
        said = str(exc) or "stopped; nothing half-written is kept"  # a run that keeps nothing says nothing itself
        err_console.print(f"[bold yellow]interrupted:[/] {said}", highlight=False, soft_wrap=True)
        raise typer.Exit(130) from None


def sample_path(path: Path) -> Path:
    """A recording or mapping path as given; `datasets/NAME` where no such file is here is the
    sample NAME shipped with sgmorph, so that the README's import works from any directory."""
    if path.exists() or path.parent != Path("datasets"):
        return path
    from importlib import resources

    try:
        shipped = Path(str(resources.files("sgmorph_datasets").joinpath(path.name)))
    except ModuleNotFoundError:  # an install from before the samples were package data
        return path
    return shipped if shipped.exists() else path


def parse_design(text: str) -> list[float] | str:
    """--design 'v1,v2,...' or 'random'; anything else is a usage error (whether the numbers
    suit the robot is the library's to say, exit 1)."""
    if text.strip().lower() == "random":
        return "random"
    try:
        return [float(v) for v in text.split(",")]  # an empty field is an error, not a dropped value
    except ValueError:
        usage_error(f"--design must be 'random' or comma-separated numbers, got {text!r}")


def parse_ids(text: str, option: str) -> list[str]:
    """A comma-separated list of ids ('hc4,hc2'); an empty entry is a usage error."""
    ids = [v.strip() for v in text.split(",")]
    if not all(ids):
        usage_error(f"{option} must be comma-separated ids without empty entries, got {text!r}")
    return ids


def field_docs(cls: type) -> dict[str, str]:
    """The docstrings written below the fields of a dataclass, by field name, on one line each."""
    (node,) = ast.parse(textwrap.dedent(inspect.getsource(cls))).body
    docs = {}
    for stmt, doc in zip(node.body, node.body[1:]):  # type: ignore[attr-defined]
        if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and isinstance(doc, ast.Expr)
                and isinstance(doc.value, ast.Constant) and isinstance(doc.value.value, str)):
            docs[stmt.target.id] = " ".join(doc.value.value.split())
    return docs


def field_options(cls: type, into: str, default_help: str = "Default: {}.") -> Callable[[Command], Command]:
    """Decorate a command with one option per field of the dataclass `cls`: `--field-name`
    (underscores become dashes), of the field's type, None when not given, its help the field's
    docstring and `default_help` filled with the field's default. The command gets the values as
    one dict, the parameter `into`, whose place in the signature the options take; a field added
    to `cls` becomes an option by itself."""
    fields = dataclasses.fields(cls)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)

    def decorate(command: Command) -> Command:
        signature = inspect.signature(command)
        names = list(signature.parameters)
        clash = sorted({f.name for f in fields} & set(names))
        if clash:
            raise TypeError(f"{command.__name__}: parameters {clash} are also fields of {cls.__name__}")
        options = [
            inspect.Parameter(f.name, inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=hints[f.name], default=typer.Option(
                None, "--" + f.name.replace("_", "-"), help=f"{docs.get(f.name, '')} {default_help.format(f.default)}".strip()))
            for f in fields
        ]
        at = names.index(into)
        params = list(signature.parameters.values())

        @functools.wraps(command)
        def with_fields(*args: Any, **kwargs: Any) -> Any:
            values = {f.name: kwargs.pop(f.name) for f in fields}
            return command(*args, **kwargs, **{into: values})

        with_fields.__signature__ = signature.replace(  # type: ignore[attr-defined]
            parameters=params[:at] + options + params[at + 1:])
        with_fields.__annotations__ = {k: v for k, v in command.__annotations__.items() if k != into}
        return typing.cast(Command, with_fields)

    return decorate
