"""`sgmorph quickstart`: README's main job on the embedded default, with progress all the way."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

from sgmorph.quickstart import QuickstartPlan
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output


def register(app: typer.Typer) -> None:
    @app.command("quickstart")
    def quickstart(
        env: str = options.field_option(QuickstartPlan, "family", "--env"),
        designs_per_graph: int = options.field_option(QuickstartPlan, "designs_per_graph", "--designs-per-graph", min=1),
        episodes: int = options.field_option(QuickstartPlan, "episodes_per_design", "--episodes", min=1),
        iterations: int = options.field_option(QuickstartPlan, "iterations", "--iterations", min=1),
        top: int = options.field_option(QuickstartPlan, "top", "--top", min=1),
        particles: int = options.field_option(QuickstartPlan, "particles", "--particles", min=1),
        pso_iters: int = options.field_option(QuickstartPlan, "pso_iters", "--pso-iters", min=1),
        seed: int = options.field_option(QuickstartPlan, "seed", "--seed", min=0),
        threads: int = options.ThreadsOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Build a small store, train a generalist on it and propose the best designs."""
        from sgmorph.quickstart import run_quickstart
        from sgmorph.store import Store
        from sgmorph_cli.advisor_cmd import print_proposal, print_warnings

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
        print_warnings(proposal.generalist.warnings(proposal.family))
        rows = proposal.rows(top)
        if json_out:
            output.print_json(rows)
            return
        print_proposal(proposal, rows, f"Which {env} to build next (generalist {proposal.model_id}, store {root})")
