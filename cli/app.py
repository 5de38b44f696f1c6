"""The `sgmorph` command: thin typer commands that parse, call sgmorph, print.

A command's module (and what it imports: torch, PyBullet, DuckDB) is imported only when that
command runs or shows its own help: `sgmorph --help` lists the commands from COMMANDS, so a
shell user waits for none of them (docs/benchmarks.md, row "CLI start-up").
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping
from typing import TYPE_CHECKING, Any

import typer
from typer.core import TyperCommand

from sgmorph_cli import errors, output

if TYPE_CHECKING:  # typer carries its own copy of click; the installed one costs 30 ms to import
    import click

COMMANDS: dict[str, tuple[str, str]] = {
    "envs": ("sim_cmd", "List robot families (built-in, on $SGMORPH_FAMILY_PATH, and those the store holds), their "
             "morphologies (graphs) and design parameters."),
    "render": ("sim_cmd", "Save a side-on PNG of a robot (G, ξ) in its start pose, or film a stored episode (--episode)."),
    "collect": ("collect_cmd", "Run a policy on a PyBullet robot (G, ξ) and commit its episodes to the store."),
    "quickstart": ("quickstart_cmd", "Build a small store, train a generalist on it and propose the best designs."),
    "import": ("import_cmd", "Import a lab recording into the store (checked completely before anything is written)."),
    "propose": ("advisor_cmd", "Which robot to build next: PSO of the generalist's objective per graph (or a GP on the "
                "evaluated designs: --advisor), ranked."),
    "score": ("advisor_cmd", "Score given designs with the generalist's objective, as propose would, without a search."),
    "landscape": ("advisor_cmd", "Map the predicted performance over a graph's design space (PNG): its two parameters "
                  "as axes, or with more parameters a 2-D PCA plane with the loadings beside it."),
    "train-generalist": ("learn_cmd", "Train the generalist (Graph-SAC) of a family offline on all its stored training "
                         "experience."),
    "distill": ("learn_cmd", "Pre-train a specialist (MLP SAC) for a new (G, ξ) from the generalist (GNN-to-MLP "
                "transfer)."),
    "coadapt": ("coadapt_cmd", "Co-adapt designs and controllers (Algorithm 1); run again with the same command to "
                "resume."),
    "report": ("coadapt_cmd", "Plots of co-adaptation runs (best-so-far per method, per graph, episodic returns) and "
               "a summary."),
    "sweep": ("sweep_cmd", "Co-adapt every family × method × seed as separate runs; run again with the same command "
              "to resume."),
    "export": ("export_cmd", "Write a stored specialist as an ONNX policy (deterministic actions) with a sidecar JSON "
               "of the observation layout, its normalisation and the action scaling; or a robot, given or proposed, "
               "as URDF or MJCF: its links, joints, limits, masses, inertias and motors as sgmorph simulates it "
               "(docs/deploy.md)."),
    "export-episodes": ("export_episodes_cmd", "Write stored episodes of one robot as a Minari dataset or a LeRobot "
                        "dataset (v3.0, fps from the control period), with the mapping that imports them back "
                        "(docs/importing.md)."),
    "verify": ("verify_cmd", "Check advice before building: train each proposal and random controls from scratch, "
               "compare."),
    "store": ("store_cmd", "Inspect, query, validate, compact, merge and edit the experience store."),
}
"""Each command, in the order of `sgmorph --help`: the module under sgmorph_cli whose
register(app) adds it, and the first paragraph of its help (a test checks it against the
command's own)."""


def load_commands(module_name: str, debug: click.Parameter | None) -> dict[str, click.Command]:
    """The click commands that sgmorph_cli.<module_name>.register adds, with the global --debug."""
    module = importlib.import_module(f"sgmorph_cli.{module_name}")
    scratch = typer.Typer()
    module.register(scratch)
    group = typer.main.get_group(scratch)
    errors.tidy_help(group, debug)
    return dict(group.commands)


class LazyCommands(MutableMapping[str, "click.Command"]):
    """The group's commands by name: all of COMMANDS are listed, a command is built (its
    module imported) when it is first looked up."""

    def __init__(self, debug: click.Parameter | None) -> None:
        self.debug = debug
        self.loaded: dict[str, click.Command] = {}

    def __getitem__(self, name: str) -> click.Command:
        if name not in self.loaded:
            if name not in COMMANDS:
                raise KeyError(name)
            self.loaded.update(load_commands(COMMANDS[name][0], self.debug))
        return self.loaded[name]

    def __setitem__(self, name: str, command: click.Command) -> None:
        self.loaded[name] = command

    def __delitem__(self, name: str) -> None:
        del self.loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter({**dict.fromkeys(COMMANDS), **self.loaded})

    def __len__(self) -> int:
        return len(list(iter(self)))


class LazyGroup(errors.OneLineErrors):
    """The `sgmorph` group over LazyCommands: its own help lists each command with its help
    from COMMANDS, without building it."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.commands = LazyCommands(next((p for p in self.params if p.name == "debug"), None))  # type: ignore[assignment]
        self.listing = False

    def format_help(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        self.listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self.listing = False

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.commands)  # the names, without building the commands

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if self.listing and cmd_name in COMMANDS and cmd_name not in self.commands.loaded:  # type: ignore[attr-defined]
            return TyperCommand(cmd_name, help=COMMANDS[cmd_name][1])
        return super().get_command(ctx, cmd_name)


app = typer.Typer(
    name="sgmorph",
    help="Which robot should we build next? Data pipeline and design advisor for robot co-design (SG-MOrph).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    cls=LazyGroup,
)


def _version(shown: bool) -> None:
    if shown:
        from sgmorph import __version__

        output.console.print(f"sgmorph {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _global(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors."),
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_version, help="Print the version and exit."),
) -> None:
    errors.DEBUG["on"] = debug


def main() -> None:
    app()
