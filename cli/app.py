"""The `sgmorph` command: thin typer commands that parse, call sgmorph, print."""

from __future__ import annotations

import typer

from sgmorph_cli import advisor_cmd
from sgmorph_cli import coadapt_cmd
from sgmorph_cli import collect_cmd
from sgmorph_cli import errors
from sgmorph_cli import output
from sgmorph_cli import export_cmd
from sgmorph_cli import export_episodes_cmd
from sgmorph_cli import import_cmd
from sgmorph_cli import learn_cmd
from sgmorph_cli import quickstart_cmd
from sgmorph_cli import sim_cmd
from sgmorph_cli import store_cmd
from sgmorph_cli import sweep_cmd
from sgmorph_cli import verify_cmd

app = typer.Typer(
    name="sgmorph",
    help="Which robot should we build next? Data pipeline and design advisor for robot co-design (SG-MOrph).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    cls=errors.OneLineErrors,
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


sim_cmd.register(app)
store_cmd.register(app)
collect_cmd.register(app)
quickstart_cmd.register(app)
import_cmd.register(app)
advisor_cmd.register(app)
learn_cmd.register(app)
coadapt_cmd.register(app)
sweep_cmd.register(app)
export_cmd.register(app)
export_episodes_cmd.register(app)
verify_cmd.register(app)


def main() -> None:
    app()
