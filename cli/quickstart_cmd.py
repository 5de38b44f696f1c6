"""`sgmorph quickstart`: README's main job on the embedded default, with progress all the way."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output


def register(app: typer.Typer) -> None:
    @app.command("quickstart")
    def quickstart(
        env: str = typer.Option("halfcheetah", "--env", help="Built-in or user family."),
        designs_per_graph: int = typer.Option(2, "--designs-per-graph", min=1, help="Random designs per graph."),
        episodes: int = typer.Option(2, "--episodes", min=1, help="Random-action episodes per design."),
        iterations: int = typer.Option(400, "--iterations", min=1, help="Graph-SAC updates of the generalist."),
        top: int = typer.Option(5, "--top", min=1, help="Candidates to show."),
        particles: int = typer.Option(40, "--particles", min=1, help="PSO particles per graph."),
        pso_iters: int = typer.Option(20, "--pso-iters", min=1, help="PSO iterations per graph."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the designs, the episodes and the weights."),
        threads: int = options.ThreadsOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Build a small store, train a generalist on it and propose the best designs."""
        from sgmorph.quickstart import QuickstartPlan, run_quickstart
        from sgmorph.store import Store
        from sgmorph_cli.advisor_cmd import calibration_line, print_designs

        options.set_threads(threads)
        plan = QuickstartPlan(env, designs_per_graph, episodes, iterations, top, particles, pso_iters, seed)
        root = options.store_path(store)
        columns = (TextColumn("{task.description:<9}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("{task.fields[note]}"))
        with output.progress(*columns, hidden=json_out) as bar:
            tasks: dict[str, Any] = {}

            def step(stage: str, event: dict[str, Any]) -> None:
                done, total, note = {
                    "collect": lambda e: (e["design"], e["designs"], f"{e['morphology']}" + (" (stored)" if e.get("skipped") else f" return {e['return']:.2f}")),
                    "train": lambda e: (e["iteration"], e["iterations"], f"q_loss {e.get('q_loss', float('nan')):.4g}"),
                    "propose": lambda e: (e["done"], e["total"], f"PSO {e['morphology']}"),
                }[stage](event)
                key = stage if stage != "propose" else f"propose {event['morphology']}"
                if key not in tasks:
                    tasks[key] = bar.add_task(stage, total=total, note="")
                bar.update(tasks[key], completed=done, note=note)

            proposal = errors.run(lambda: run_quickstart(Store(root), plan, step))
        rows = proposal.rows(top)
        if json_out:
            output.print_json(rows)
            return
        print_designs(rows, f"Which {env} to build next (generalist {proposal.model_id}, store {root})",
                      "* selected to build next")
        if proposal.calibration is not None:
            output.console.print(calibration_line(proposal.calibration.to_json()), highlight=False)
