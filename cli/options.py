"""The options the commands share and how their values are read: the store and output folders,
--json, --threads, --device, finite floats, designs and id lists, and one option per field of
a dataclass (the Scale of coadapt and sweep)."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
import typing
from pathlib import Path
from typing import Any, Callable, TypeVar

import typer

from sgmorph.outputs import check_folder
from sgmorph_cli.errors import fail, run, usage_error

StoreOption = typer.Option(None, "--store", help="Store root (default: $SGMORPH_STORE or ./sgmorph-store).")
JsonOption = typer.Option(False, "--json", help="Print JSON instead of a table.")
ThreadsOption = typer.Option(None, "--threads", min=0, show_default=False,
                             help="torch threads (default: the config's num_threads, else 1; "
                                  "0: torch's default, all cores).")
DeviceOption = typer.Option("auto", "--device", help="Where the networks compute: auto (the first CUDA GPU torch "
                            "sees, else the CPU), cpu, cuda or cuda:N.")

SetOption = typer.Option(None, "--set", help="Override one learning setting by its config name, e.g. --set "
                         "graph_sac.alpha=0.02 (repeatable; docs/learning.md lists them).")

DEFAULT_THREADS = 1
"""torch threads of a command without --threads. These networks are small, so a second thread
buys little on an idle machine and loses much beside a busy core (docs/benchmarks.md,
"Threads under load")."""

Command = TypeVar("Command", bound=Callable[..., Any])


def finite_float(text: str) -> float:
    """The type of every float option: a number, and not nan or inf, which click's float type
    takes and which would then run as settings (`--gnn-prior nan`)."""
    try:
        value = float(text)
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise typer.BadParameter(f"must be a finite number, not {value}")
    return value


def at_least_zero(text: str) -> float:
    """A finite float option that is 0 or more (resources such as --num-cpus)."""
    value = finite_float(text)
    if value < 0:
        raise typer.BadParameter(f"must be 0 or more, not {text}")
    return value


def store_path(store: Path | None, write: bool = False) -> Path:
    """The store root: --store, else $SGMORPH_STORE, else ./sgmorph-store, checked before any
    work (one line, exit 1): a folder we can read (`write`: and write) in, or a missing one
    that can be created."""
    root = store if store is not None else Path(os.environ.get("SGMORPH_STORE", "sgmorph-store"))
    return run(lambda: check_folder(root, "store", write))


def checked_folder(path: Path, what: str, write: bool = False) -> Path:
    """An output or input folder (--runs, --out), checked like the store root (store_path)."""
    return run(lambda: check_folder(path, what, write))


def check_choice(value: str | None, allowed: tuple[str, ...], option: str) -> None:
    """A usage error (one line, exit 2) unless the option's value is one of `allowed` (None: not given)."""
    if value is not None and value not in allowed:
        raise typer.BadParameter(f"must be one of {', '.join(allowed)}, not {value!r}", param_hint=option)


def set_threads(threads: int | None, config_threads: int = 0) -> None:
    """Give torch the threads of --threads, else of the config's num_threads (when above 0),
    else DEFAULT_THREADS; 0 keeps torch's default. Every command that runs torch calls this,
    once, before its work. More threads hold up under load because sgmorph_cli sets
    OMP_WAIT_POLICY=PASSIVE before torch loads OpenMP (OpenMP's default spins)."""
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


def field_option(cls: type, name: str, *flags: str, **limits: Any) -> Any:
    """The option of field `name` of the dataclass `cls`: its default and its metadata["help"]."""
    (f,) = (f for f in dataclasses.fields(cls) if f.name == name)
    return typer.Option(f.default, *flags, help=f.metadata["help"], **limits)


def make_scale(name: str, settings: list[str] | None, counts: dict[str, Any] | None) -> Any:
    """--scale NAME with the counts of its flags and the learning settings of --set; a value
    the run cannot use (e.g. --max-steps 0, an unknown setting) is a usage error."""
    from sgmorph.coadapt.scales import ScaleError, make_scale as scale_of
    from sgmorph.config import ConfigError, parse_setting

    try:
        return scale_of(name, dict(parse_setting(text) for text in settings or []), **(counts or {}))
    except (ScaleError, ConfigError) as exc:
        usage_error(str(exc))


def option_field(default: Any, *flags: str, **settings: Any) -> Any:
    """A field of an option record for field_options: its default, and the option of `flags`
    with that default and `settings` (help, limits, parser)."""
    return dataclasses.field(default=default, metadata={"option": typer.Option(default, *flags, **settings)})


def field_options(cls: type, into: str, default_help: str = "Default: {}.") -> Callable[[Command], Command]:
    """Decorate a command with one option per field of the dataclass `cls` that has an option
    (metadata["option"], used as it is) or a help (metadata["help"]: `--field-name`, underscores
    become dashes, of the field's type, floats finite, None when not given, its help that help
    and `default_help` filled with the field's default). The command gets the values as one
    dict, the parameter `into`, whose place in the signature the options take; a field added to
    `cls` becomes an option by itself."""
    fields = [f for f in dataclasses.fields(cls) if "help" in f.metadata or "option" in f.metadata]
    hints = typing.get_type_hints(cls)

    def option(f: dataclasses.Field[Any]) -> inspect.Parameter:
        given = f.metadata.get("option")
        if given is None:
            parser = {"parser": finite_float} if hints[f.name] is float else {}
            given = typer.Option(None, "--" + f.name.replace("_", "-"),
                                 help=f"{f.metadata['help']} {default_help.format(f.default)}", **parser)
        return inspect.Parameter(f.name, inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=hints[f.name],
                                 default=given)

    def decorate(command: Command) -> Command:
        signature = inspect.signature(command)
        names = list(signature.parameters)
        clash = sorted({f.name for f in fields} & set(names))
        if clash:
            raise TypeError(f"{command.__name__}: parameters {clash} are also fields of {cls.__name__}")
        at = names.index(into)
        params = list(signature.parameters.values())

        @functools.wraps(command)
        def with_fields(*args: Any, **kwargs: Any) -> Any:
            values = {f.name: kwargs.pop(f.name) for f in fields}
            return command(*args, **kwargs, **{into: values})

        with_fields.__signature__ = signature.replace(  # type: ignore[attr-defined]
            parameters=params[:at] + [option(f) for f in fields] + params[at + 1:])
        with_fields.__annotations__ = {k: v for k, v in command.__annotations__.items() if k != into}
        return typing.cast(Command, with_fields)

    return decorate
