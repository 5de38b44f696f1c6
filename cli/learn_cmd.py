"""Commands of the learning core: `train-generalist` (Graph-SAC on the store) and `distill`."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from sgmorph.config import DistillConfig, GraphSACConfig, LearningConfig, load_config
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output

ConfigOption = typer.Option(None, "--config", help="JSON or YAML file of hyperparameters (sections sac, graph_sac, distill).")


@dataclass(frozen=True)
class LearnOptions:
    """The options every learning command takes, given to it as one record (options.field_options)."""

    threads: int | None = field(default=None, metadata={"option": options.ThreadsOption})
    config_file: Path | None = field(default=None, metadata={"option": ConfigOption})
    overrides: list[str] | None = field(default=None, metadata={"option": options.SetOption})
    device: str = field(default="auto", metadata={"option": options.DeviceOption})
    store: Path | None = field(default=None, metadata={"option": options.StoreOption})
    json_out: bool = field(default=False, metadata={"option": options.JsonOption})


def _progress(json_out: bool) -> "contextlib.AbstractContextManager[Progress]":
    columns = (TextColumn("{task.description}"), MofNCompleteColumn(), BarColumn(), TimeElapsedColumn(),
               TextColumn("{task.fields[losses]}"))
    return output.progress(*columns, hidden=json_out)


def _losses(metrics: dict[str, float]) -> str:
    return "  ".join(f"{k} {v:.4g}" for k, v in metrics.items())


def _config(common: LearnOptions, extra: list[str] | None = None) -> LearningConfig:
    config = load_config(common.config_file, (common.overrides or []) + (extra or []))
    options.set_threads(common.threads, config.num_threads)
    return config


def _print_result(result: dict[str, Any], json_out: bool) -> None:
    if json_out:
        output.print_json(result)
        return
    for key, value in result.items():
        output.console.print(f"{key}: {_losses(value) if isinstance(value, dict) else value}", highlight=False)


def register(app: typer.Typer) -> None:
    @app.command("train-generalist")
    @options.field_options(LearnOptions, "given")
    def train_generalist_cmd(
        env: str = typer.Option(None, "--env", help="Family to train (default: every family in the store)."),
        morphology: list[str] = typer.Option(None, "--morphology", help="Only these stored morphologies (repeatable)."),
        iterations: int = typer.Option(None, "--iterations", min=1, help=f"Graph-SAC updates (default: graph_sac.iterations, {GraphSACConfig().iterations})."),
        resume: bool = typer.Option(False, "--resume", help="Continue the newest generalist of the family (weights and optimiser)."),
        seed: int = typer.Option(None, "--seed", min=0, help="Seed of the batches and the initial weights."),
        include_evaluation: bool = typer.Option(False, "--include-evaluation", help="Train on the episodes collected with --purpose evaluation too (left out by default)."),
        given: dict[str, Any] | None = None,  # the options of LearnOptions
    ) -> None:
        """Train the generalist (Graph-SAC) of a family offline on all its stored training experience."""
        from sgmorph.rl.families import train_generalists

        common = LearnOptions(**(given or {}))
        chosen_device = options.use_device(common.device)

        def work() -> list[dict[str, Any]]:
            from sgmorph.store import Store

            _config(common)  # checked before the store is touched
            st = Store(options.store_path(common.store, write=True), must_exist=True)
            with _progress(common.json_out) as bar:
                tasks: dict[str, Any] = {}

                def show(family: str, it: int, total: int, metrics: dict[str, float]) -> None:
                    if family not in tasks:
                        tasks[family] = bar.add_task(f"train-generalist {family}", total=total, losses="")
                    bar.update(tasks[family], completed=it, losses=_losses(metrics))

                return train_generalists(st, env, common.config_file, common.overrides or [], iterations, resume,
                                         morphology, seed, show, chosen_device, include_evaluation)

        results = errors.run(work)
        output.print_device(chosen_device)
        if common.json_out:
            output.print_json(results)
        else:
            for r in results:
                _print_result(r, False)

    @app.command("distill")
    @options.field_options(LearnOptions, "given")
    def distill_cmd(
        env: str = typer.Option(..., "--env", help="Family name (or path of a family .json)."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (see `sgmorph envs`)."),
        design: str = typer.Option(..., "--design", help="v1,v2,... in the order of the design parameters, or random."),
        generalist: str = typer.Option(None, "--generalist", help="Model id of the generalist (default: the newest of the family)."),
        iterations: int = typer.Option(None, "--iterations", min=1, help=f"Transfer updates (default: distill.iterations, {DistillConfig().iterations})."),
        dataset_size: int = typer.Option(None, "--dataset-size", min=1, help=f"Imagined states (default: distill.dataset_size, {DistillConfig().dataset_size})."),
        seed: int = typer.Option(None, "--seed", min=0, help="Seed of the design sample, the imagined states and the weights."),
        given: dict[str, Any] | None = None,  # the options of LearnOptions
    ) -> None:
        """Pre-train a specialist (MLP SAC) for a new (G, ξ) from the generalist (GNN-to-MLP transfer)."""
        from sgmorph.morphology import find_family
        from sgmorph.rl.training import distill_specialist

        common = LearnOptions(**(given or {}))
        chosen_device = options.use_device(common.device)

        def work() -> dict[str, Any]:
            import numpy as np

            from sgmorph.store import Store

            extra = [f"distill.iterations={iterations}"] if iterations else []
            extra += [f"distill.dataset_size={dataset_size}"] if dataset_size else []
            config = _config(common, extra)
            st = Store(options.store_path(common.store, write=True))
            morph = find_family(env, st).morphology(morphology)
            parsed = options.parse_design(design)
            x = morph.design_space.sample(seed=seed) if parsed == "random" else morph.validate_design(parsed)
            st.check_exists()
            with _progress(common.json_out) as bar:
                task = bar.add_task(f"distill {morph.family}/{morphology}", total=config.distill.iterations, losses="")

                def show(it: int, metrics: dict[str, float]) -> None:
                    bar.update(task, completed=it, losses=_losses(metrics))

                result = distill_specialist(st, morph, np.asarray(x), config, generalist, seed, show, chosen_device)
            return {"design": x.tolist(), **result}

        result = errors.run(work)
        output.print_device(chosen_device)
        _print_result(result, common.json_out)
