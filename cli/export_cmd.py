"""`sgmorph export`: a stored specialist as a policy file for the robot's computer."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        model: str = typer.Option(..., "--model", help="Model id of a stored specialist (sgmorph store query 'SELECT model_id, kind FROM models')."),
        format: str = typer.Option("onnx", "--format", help="File format: onnx."),
        out: Path = typer.Option(None, "-o", "--out", help="The .onnx file to write (default <model id>.onnx); its sidecar .json goes beside it."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Write a stored specialist as an ONNX policy (deterministic actions) with a sidecar JSON
        of the observation layout, its normalisation and the action scaling (docs/deploy.md)."""
        from sgmorph.rl.export import export_onnx
        from sgmorph.store import Store

        options.check_choice(format, ("onnx",), "--format")

        def work() -> dict[str, Any]:
            return export_onnx(Store(options.store_path(store), must_exist=True), model, out)

        result = errors.run(work)
        if json_out:
            output.print_json(result)
        else:
            output.console.print(f"wrote {result['onnx']} and {result['sidecar']} "
                                 f"({result['family']}/{result['morphology']})", highlight=False, soft_wrap=True)
