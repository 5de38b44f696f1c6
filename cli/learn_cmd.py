"""Commands of the learning core: `train-generalist` (Graph-SAC on the store) and `distill`."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from sgmorph.config import LearningConfig, load_config
from sgmorph.store import Store
from sgmorph_cli import common

ConfigOption = typer.Option(None, "--config", help="JSON or YAML file of hyperparameters (sections sac, graph_sac, distill).")
SetOption = typer.Option(None, "--set", help="Override one hyperparameter, e.g. --set graph_sac.alpha=0.02 (repeatable).")


def _progress(json_out: bool) -> "contextlib.AbstractContextManager[Progress]":
    columns = (TextColumn("{task.description}"), MofNCompleteColumn(), BarColumn(), TimeElapsedColumn(),
               TextColumn("{task.fields[losses]}"))
    return common.progress(*columns, hidden=json_out)


def _losses(metrics: dict[str, float]) -> str:
    return "  ".join(f"{k} {v:.4g}" for k, v in metrics.items())


def _config(config_file: Path | None, overrides: list[str] | None, threads: int | None) -> LearningConfig:
    config = load_config(config_file, overrides or [])
    common.set_threads(threads, config.num_threads)
    return config


def _print_result(result: dict[str, Any], json_out: bool) -> None:
    if json_out:
        common.print_json(result)
        return
    for key, value in result.items():
        common.console.print(f"{key}: {_losses(value) if isinstance(value, dict) else value}", highlight=False)


def register(app: typer.Typer) -> None:
    @app.command("train-generalist")
    def train_generalist_cmd(
        env: str = typer.Option(None, "--env", help="Family to train (default: every family in the store)."),
        morphology: list[str] = typer.Option(None, "--morphology", help="Only these stored morphologies (repeatable)."),
        iterations: int = typer.Option(None, "--iterations", min=1, help="Graph-SAC updates (default graph_sac.iterations, 10000)."),
        resume: bool = typer.Option(False, "--resume", help="Continue the newest generalist of the family (weights and optimiser)."),
        seed: int = typer.Option(None, "--seed", min=0, help="Seed of the batches and the initial weights."),
        include_evaluation: bool = typer.Option(False, "--include-evaluation", help="Train on the episodes collected with --purpose evaluation too (left out by default)."),
        threads: int = common.ThreadsOption,
        config_file: Path = ConfigOption,
        overrides: list[str] = SetOption,
        device: str = common.DeviceOption,
        store: Path = common.StoreOption,
        json_out: bool = common.JsonOption,
    ) -> None:
        """Train the generalist (Graph-SAC) of a family offline on all its stored training experience."""
        from sgmorph.rl.families import train_generalists

        chosen_device = common.use_device(device)

        def work() -> list[dict[str, Any]]:
            _config(config_file, overrides, threads)  # checked before the store is touched
            st = Store(common.store_path(store, write=True), must_exist=True)
            with _progress(json_out) as bar:
                tasks: dict[str, Any] = {}

                def show(family: str, it: int, total: int, metrics: dict[str, float]) -> None:
                    if family not in tasks:
                        tasks[family] = bar.add_task(f"train-generalist {family}", total=total, losses="")
                    bar.update(tasks[family], completed=it, losses=_losses(metrics))

                return train_generalists(st, env, config_file, overrides or [], iterations, resume, morphology, seed, show,
                                         chosen_device, include_evaluation)

        results = common.run(work)
        common.print_device(chosen_device)
        if json_out:
            common.print_json(results)
        else:
            for r in results:
                _print_result(r, False)

    @app.command("distill")
    def distill_cmd(
        env: str = typer.Option(..., "--env", help="Family name (or path of a family .json)."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (see `sgmorph envs`)."),
        design: str = typer.Option(..., "--design", help="v1,v2,... in the order of the design parameters, or random."),
        generalist: str = typer.Option(None, "--generalist", help="Model id of the generalist (default: the newest of the family)."),
        iterations: int = typer.Option(None, "--iterations", min=1, help="Transfer updates (default distill.iterations, 20000)."),
        dataset_size: int = typer.Option(None, "--dataset-size", min=1, help="Imagined states (default 200000)."),
        seed: int = typer.Option(None, "--seed", min=0, help="Seed of the design sample, the imagined states and the weights."),
        threads: int = common.ThreadsOption,
        config_file: Path = ConfigOption,
        overrides: list[str] = SetOption,
        device: str = common.DeviceOption,
        store: Path = common.StoreOption,
        json_out: bool = common.JsonOption,
    ) -> None:
        """Pre-train a specialist (MLP SAC) for a new (G, ξ) from the generalist (GNN-to-MLP transfer)."""
        from sgmorph.morphology import find_family
        from sgmorph.rl.training import distill_specialist

        chosen_device = common.use_device(device)

        def work() -> dict[str, Any]:
            extra = [f"distill.iterations={iterations}"] if iterations else []
            extra += [f"distill.dataset_size={dataset_size}"] if dataset_size else []
            config = _config(config_file, (overrides or []) + extra, threads)
            st = Store(common.store_path(store, write=True))
            morph = find_family(env, st).morphology(morphology)
            parsed = common.parse_design(design)
            x = morph.design_space.sample(seed=seed) if parsed == "random" else morph.validate_design(parsed)
            st.check_exists()
            with _progress(json_out) as bar:
                task = bar.add_task(f"distill {morph.family}/{morphology}", total=config.distill.iterations, losses="")

                def show(it: int, metrics: dict[str, float]) -> None:
                    bar.update(task, completed=it, losses=_losses(metrics))

                result = distill_specialist(st, morph, np.asarray(x), config, generalist, seed, show, chosen_device)
            return {"design": x.tolist(), **result}

        result = common.run(work)
        common.print_device(chosen_device)
        _print_result(result, json_out)
