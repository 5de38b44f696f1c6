"""`sgmorph export-episodes`: a store's episodes as a Minari or LeRobot dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from sgmorph_cli import errors, options, output

DATASET_FORMATS = ("minari", "lerobot")


def register(app: typer.Typer) -> None:
    @app.command("export-episodes")
    def export_episodes_cmd(
        format: str = typer.Option(..., "--format", help="minari or lerobot."),
        out: Path = typer.Option(..., "-o", "--out", help="The dataset folder to make (its parent must exist); a "
                                 "Minari dataset's folder is named by its id, NAME-vN."),
        where: str = typer.Option("true", "--where", help="SQL condition on the store's episodes view choosing "
                                  "the episodes (one family, morphology and design), e.g. \"morphology = 'hc2'\"."),
        force: bool = typer.Option(False, "--force", help="Replace the folder if it exists."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Write stored episodes of one robot as a Minari dataset or a LeRobot dataset (v3.0, fps
        from the control period), with the mapping that imports them back (docs/importing.md)."""
        options.check_choice(format, DATASET_FORMATS, "--format")

        def work() -> dict[str, Any]:
            from sgmorph.ingest.datasets import dataset_folder, export_episodes
            from sgmorph.store import Store

            dataset_folder(out, format, force)  # a bad -o fails before the store is read
            return export_episodes(Store(options.store_path(store), must_exist=True), format, out, where, force)

        result = errors.run(work)
        if json_out:
            output.print_json(result)
            return
        output.console.print(_summary(result), highlight=False, soft_wrap=True)


def _summary(result: dict[str, Any]) -> str:
    return (f"wrote {result['path']} ({result['format']}: {result['episodes']} episodes, {result['steps']} steps of "
            f"{result['family']}/{result['morphology']} at {result['fps']:.4g} fps; import it back with --mapping "
            f"{result['mapping']})")
