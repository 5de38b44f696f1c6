"""`sgmorph import`: lab recordings (ROS 2 bags, MCAP, CSV, Parquet, HDF5) into the store."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.markup import escape
from rich.table import Table

from sgmorph.ingest.formats import FORMATS
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output

if TYPE_CHECKING:
    from sgmorph.ingest import ImportReport


def _print(report: ImportReport) -> None:
    verb = "would import" if report.dry_run else "imported"
    output.console.print(
        f"{verb} {report.episodes} episodes, {report.steps} steps ({report.duration_s:.1f} s) of "
        f"{report.family}/{report.morphology} from {escape(report.path)} ({report.format})",
        highlight=False,
    )
    table = Table(title="per-field values (observation units)", title_justify="left")
    for col in ("field", "min", "max", "mean"):
        table.add_column(col, justify="left" if col == "field" else "right")
    for name, row in report.fields.items():
        table.add_row(name, *(f"{row[k]:.4g}" for k in ("min", "max", "mean")))
    output.console.print(table)
    for reason in report.skipped:
        output.console.print(f"[yellow]skipped[/] {escape(reason)}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add the `import` command to the app."""

    @app.command("import")
    def import_(
        path: Path = typer.Argument(..., help="Recording: a ROS 2 bag (folder, .db3, .mcap), .csv, .parquet, .h5, or a folder of them."),
        fmt: str = typer.Option("auto", "--format", help=f"auto|{'|'.join(FORMATS)}."),
        mapping: Path = typer.Option(..., "--mapping", help="Mapping file (YAML), see docs/importing.md."),
        env: str = typer.Option(None, "--env", help="Family (default: the mapping's robot.env)."),
        morphology: str = typer.Option(None, "--morphology", help="Morphology id (default: the mapping's robot.morphology)."),
        design: str = typer.Option(None, "--design", help="Design values v1,v2,... (default: the mapping's robot.design)."),
        dry_run: bool = typer.Option(False, "--dry-run", help="Check and report, write nothing."),
        force: bool = typer.Option(False, "--force", help="Import a recording that was imported before."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Import a lab recording into the store (checked completely before anything is written)."""
        from sgmorph.ingest import import_recording
        from sgmorph.store import Store

        options.check_choice(fmt, ("auto", *FORMATS), "--format")
        parsed = options.parse_design(design) if design is not None else None
        report = errors.run(lambda: import_recording(
            options.sample_path(path), options.sample_path(mapping), Store(options.store_path(store)), fmt=fmt, env=env, morphology_id=morphology,
            design=parsed, dry_run=dry_run, force=force))
        if json_out:
            output.print_json(report.to_json())
        else:
            _print(report)
