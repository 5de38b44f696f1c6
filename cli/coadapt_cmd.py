"""`coadapt` (Algorithm 1 and its baselines, resumable) and `report` (plots and summary of runs)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

from sgmorph.coadapt.scales import Scale
from sgmorph.config import PRECISIONS
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output

RunsOption = typer.Option(None, "--runs", help="Folder of run stores (default: $SGMORPH_RUNS or ./sgmorph-runs).")


def runs_path(runs: Path | None, write: bool = False) -> Path:
    """--runs, else $SGMORPH_RUNS, else ./sgmorph-runs; checked before any work (options.store_path)."""
    return options.checked_folder(runs if runs is not None else Path(os.environ.get("SGMORPH_RUNS", "sgmorph-runs")),
                                 "folder of runs", write)


def _print_run(result: dict[str, Any]) -> None:
    best = result["best"] or {}
    output.console.print(
        f"{result['run_id']}: {result['designs_built']}/{result['planned_cycles']} designs, {result['episodes']} episodes; "
        f"best {best.get('morphology')} {best.get('design')} return {best.get('best_return')}", highlight=False)


def register(app: typer.Typer) -> None:
    @app.command("coadapt")
    @options.field_options(Scale, "scale_values", "--scale paper: {}.")
    def coadapt_cmd(
        env: str = typer.Option(..., "--env", help="Family (halfcheetah, crawler, multiped, multiped-stairs, one the store holds, or the path of a family .json)."),
        method: str = typer.Option("sgmorph", "--method", help="sgmorph | random | predictor | gnn-only | no-transfer."),
        scale: str = typer.Option("small", "--scale", help="paper | small | tiny (every value below overrides it)."),
        seed: int = typer.Option(0, "--seed", min=0, help="Run seed: designs, resets and weights follow from it."),
        gnn_prior: float = typer.Option(0.0, "--gnn-prior", parser=options.finite_float, help="Weight of a KL prior of the specialist towards the generalist (sgmorph only)."),
        scale_values: dict[str, Any] | None = None,  # one option per count of Scale (--initial-episodes, ...)
        settings: list[str] = options.SetOption,
        precision: str = typer.Option("auto", "--precision", help="Matrix products of every update and objective: auto "
                                      "(bfloat16 where the CPU or GPU has it natively), float32 or bfloat16; an explicit value "
                                      "gets its own run id."),
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        runs: Path = RunsOption,
        store: Path = typer.Option(None, "--store", help="Store whose families --env may name (default: $SGMORPH_STORE or ./sgmorph-store); the run itself has its own store."),
        json_out: bool = options.JsonOption,
    ) -> None:
        """Co-adapt designs and controllers (Algorithm 1); run again with the same command to resume."""
        from sgmorph.coadapt import RunSpec, coadapt
        from sgmorph.coadapt.plan import METHODS
        from sgmorph.coadapt.scales import SCALES
        from sgmorph.morphology import find_family
        from sgmorph.store import Store

        options.check_choice(method, METHODS, "--method")
        options.check_choice(scale, tuple(SCALES), "--scale")
        options.check_choice(precision, PRECISIONS, "--precision")
        chosen = options.make_scale(scale, settings, scale_values)
        chosen_device = options.use_device(device)
        options.set_threads(threads)

        def work() -> dict[str, Any]:
            root = runs_path(runs, write=True)
            family = find_family(env, Store(options.store_path(store)))
            spec = RunSpec(family.name, method, scale, chosen, seed, gnn_prior, precision, family)
            columns = (TextColumn("{task.description}"), MofNCompleteColumn(), BarColumn(), TimeElapsedColumn(),
                       TextColumn("{task.fields[info]}"))
            with output.progress(*columns, hidden=json_out) as bar:
                designs = bar.add_task("designs", total=None, info=f"{spec.run_id} ({output.device_line(chosen_device)})")
                episodes = bar.add_task("episodes", total=None, info="")

                def show(event: dict[str, Any]) -> None:
                    if event["event"] == "pretrain":
                        bar.update(designs, info=f"pretraining the generalist ({event['updates']} updates)")
                    elif event["event"] == "cycle":
                        bar.update(designs, total=event["cycles"], completed=event["cycle"] - 1,
                                   info=f"{event['kind']} {event['morphology']}")
                        bar.update(episodes, total=event["episodes"], completed=event["done"], info="")
                    else:
                        bar.update(episodes, completed=event["episode"], info=f"return {event['return']:.3f}")

                result = coadapt(root, spec, show, device=chosen_device)
                bar.update(designs, completed=result["designs_built"], info=spec.run_id)
            return result

        result = errors.run(work)
        output.print_device(chosen_device)
        if json_out:
            output.print_json(result)
        else:
            _print_run(result)

    @app.command("report")
    def report_cmd(
        out: Path = typer.Option(Path("sgmorph-report"), "--out", help="Folder for the PNGs and summary.md."),
        runs: Path = RunsOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Plots of co-adaptation runs (best-so-far per method, per graph, episodic returns) and a summary."""
        from sgmorph.report.coadapt import write_report

        result = errors.run(lambda: write_report(runs_path(runs), options.checked_folder(out, "report folder", write=True)))
        if json_out:
            output.print_json(result)
        else:
            for path in result["files"]:
                output.console.print(str(path), highlight=False)
