"""The app's options by the type of their command's parameter, read from the commands' own
signatures (not from typer's internals, which change between typer versions)."""

from __future__ import annotations

import inspect
import typing
from typing import Any, Callable

import typer.main

from sgmorph_cli.app import app


def annotation(callback: Callable[..., Any], name: str) -> Any:
    """The type of parameter `name` of a command function (string annotations resolved), or
    None for an option the function does not take (the group's `--debug` on every command)."""
    parameter = inspect.signature(callback).parameters.get(name)
    if parameter is None:
        return None
    hint = parameter.annotation
    return typing.get_type_hints(inspect.unwrap(callback))[name] if isinstance(hint, str) else hint


def float_options() -> list[tuple[str, ...]]:
    """(command path..., flag) of every option whose parameter is a float (or float | None)."""
    found = []

    def walk(command: Any, path: tuple[str, ...]) -> None:
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, (*path, name))
        if getattr(command, "callback", None) is None:
            return
        for param in command.params:
            hint = annotation(command.callback, param.name)
            if hint is float or float in typing.get_args(hint):
                found.append((*path, param.opts[0]))

    walk(typer.main.get_command(app), ())
    return found
