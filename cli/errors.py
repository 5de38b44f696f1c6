"""How the commands fail: one line on stderr and exit 1 for bad input (a traceback with
--debug), exit 2 for usage errors, exit 130 with what was kept for Ctrl-C."""

from __future__ import annotations

import copy
import sys
from typing import Any, Callable, NoReturn

import typer
from rich.markup import escape
from typer.core import TyperGroup, TyperOption

from sgmorph import interrupts
from sgmorph.errors import SgmorphError
from sgmorph_cli.output import err_console

DEBUG = {"on": False}
"""Set by the global --debug flag: show tracebacks instead of one-line errors."""

UsageError: type[Exception] = typer.BadParameter.__base__  # type: ignore[assignment]
"""click's usage error (exit 2). typer bundles its own click and exports, of its errors, only
BadParameter, a usage error about one option."""
ClickException: type[Exception] = UsageError.__base__  # type: ignore[assignment]
"""Every error click reports itself (usage errors, aborted prompts)."""


def fail(message: str) -> NoReturn:
    """Print one line to stderr and exit with status 1."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)  # '[ray]' is text
    raise typer.Exit(1)


def usage_error(message: str) -> NoReturn:
    """A usage error that no single option's value explains (e.g. options that need another): exit 2."""
    raise UsageError(message)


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


class OneLineErrors(TyperGroup):
    """The command group: a usage error (a bad option or argument) is one line on stderr, like
    every other bad input, with exit status 2; typer's own handler draws a box. Its help shows
    flags as flags and `--debug` in every command's help (tidy_help)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        tidy_help(self, next((p for p in self.params if p.name == "debug"), None))

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> NoReturn:
        interrupts.install()  # a second Ctrl-C aborts the first one's clean-up at once
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except ClickException as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # a bare `sgmorph` or `sgmorph store`: the help
                exc.show()  # type: ignore[attr-defined]
            else:
                ctx = getattr(exc, "ctx", None)
                where = f"{ctx.command_path}: " if ctx is not None else ""
                err_console.print(f"[bold red]error:[/] {where}{exc.format_message()}",  # type: ignore[attr-defined]
                                  highlight=False, soft_wrap=True)
            sys.exit(exc.exit_code)  # type: ignore[attr-defined]  # 2 for usage errors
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


def tidy_help(command: Any, debug: Any | None) -> None:
    """Help of `command` and the commands below it: a flag (`--json`, `--help`) shows no value
    type (typer shows `<bool>`, as if it took a value); every command below lists the global
    `--debug` (OneLineErrors.parse_args takes it there), as a copy that passes no value."""
    for param in [*command.params, command.get_help_option(typer.Context(command))]:
        if isinstance(param, TyperOption) and param.is_flag and param.metavar is None:
            param.metavar = ""
    for sub in getattr(command, "commands", {}).values():
        if debug is not None and not any(p.name == "debug" for p in sub.params):
            flag = copy.copy(debug)
            flag.expose_value = False
            sub.params.append(flag)
        tidy_help(sub, debug)
